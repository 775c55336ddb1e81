"""ObjectNav as a gymnasium environment: its config, the env over a controller backend, the
episode sets it draws from, the reward schemes, the visit grid, the typed records it hands on,
scripted policies, and gymnasium registration (`register_envs()`, explicit).

The names below are imported on first use (PEP 562): a module that needs only the records (the
recorder's writer process, the data tools) does not pay for the env, the simulator and numba."""

import importlib

_EXPORTS = {"ACTIONS_4": "config", "ACTIONS_6": "config", "CHALLENGE_FOV": "config", "MAX_DEPTH": "config",
            "EnvConfig": "config", "config_dict": "config", "env_config": "config",
            "EnvFactory": "objectnav_env", "ObjectNavEnv": "objectnav_env", "episode_set_for": "objectnav_env",
            "make_env": "objectnav_env", "spl": "objectnav_env",
            "EpisodeEnd": "records", "EpisodeStart": "records", "StepRecord": "records", "TargetObject": "records",
            "register_envs": "registration"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
