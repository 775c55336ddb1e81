"""ObjectNav as a gymnasium environment: its config, the env over a controller backend, the
episode sets it draws from, the reward schemes, the visit grid, the typed records it hands on,
scripted policies, and gymnasium registration (`register_envs()`, explicit)."""

from objnav_data.env.config import ACTIONS_4, ACTIONS_6, CHALLENGE_FOV, MAX_DEPTH, EnvConfig, config_dict, env_config
from objnav_data.env.objectnav_env import EnvFactory, ObjectNavEnv, episode_set_for, make_env, spl
from objnav_data.env.records import EpisodeEnd, EpisodeStart, StepRecord, TargetObject
from objnav_data.env.registration import register_envs

__all__ = ["ACTIONS_4", "ACTIONS_6", "CHALLENGE_FOV", "MAX_DEPTH", "EnvConfig", "EnvFactory", "EpisodeEnd",
           "EpisodeStart", "ObjectNavEnv", "StepRecord", "TargetObject", "config_dict", "env_config",
           "episode_set_for", "make_env", "register_envs", "spl"]
