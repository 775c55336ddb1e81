"""AI2-THOR code we did not write runs unchanged offline (`objnav-thor run`): the RoboTHOR 2021
challenge evaluator, verbatim from ../shared/third_party/robothor-challenge, and AllenAct's RoboTHOR
ObjectNav tasks (allenact-plugins 0.5.4), over real episodes, with ai2thor's own metrics; per-episode
success equals the project's env on the same actions."""

from __future__ import annotations

import gzip
import json
import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO, write_split
from objnav_data.env import make_env

CHALLENGE = REPO.parent / "shared" / "third_party" / "robothor-challenge"
# real val episodes: the first 12 of one scene (one has a zero-length path) and 6 of another
PICK = {"FloorPlan_Val1_1": list(range(12)), "FloorPlan_Val2_1": [0, 5, 26, 40, 60, 80]}
REPLAY_AGENT = '''
import json, os
from robothor_challenge.agent import Agent


class ReplayAgent(Agent):
    """Plays given action lists, one per episode in the order the challenge runs them."""

    def __init__(self, plans):
        self.plans, self.k = plans, -1

    def reset(self):
        self.k, self.t = self.k + 1, 0

    def act(self, observations):
        plan = self.plans[self.k]
        assert observations["object_goal"] == plan["target"], (observations["object_goal"], plan["target"])
        assert observations["rgb"].shape == (480, 640, 3)
        self.t += 1
        return plan["actions"][self.t - 1] if self.t <= len(plan["actions"]) else "Stop"


def build():
    return ReplayAgent, {"plans": json.load(open(os.environ["REPLAY_PLANS"]))}, False
'''


@pytest.fixture(scope="module")
def subset(robothor_dir, tmp_path_factory) -> tuple[Path, list[dict]]:
    root = tmp_path_factory.mktemp("challenge_subset")
    chosen = []
    for scene, picks in PICK.items():
        with gzip.open(robothor_dir / "val" / "episodes" / f"{scene}.json.gz", "rt") as f:
            episodes = json.load(f)
        part = [episodes[i] for i in picks]
        write_split(root, "val", scene, part)
        chosen += part
    return root, chosen


def _config(tmp: Path, **changes) -> Path:
    cfg = yaml.safe_load((CHALLENGE / "challenge_config.yaml").read_text())
    cfg["initialize"].update(changes)
    path = tmp / "challenge_config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _challenge(tmp: Path, data: Path, robothor_dir: Path, cfg: Path, agent: str, n: int = 1,
               env: dict | None = None) -> dict:
    out = tmp / f"metrics_{agent.replace('.', '_')}_{n}.json.gz"
    done = subprocess.run([sys.executable, "-m", "objnav_data.cli.thor", "run", "--dataset-dir", str(robothor_dir),
                           str(CHALLENGE / "runner.py"), "--agent", agent, "--cfg", str(cfg), "-d", str(data),
                           "--val", "-o", str(out), "-n", str(n)],
                          cwd=tmp, capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})
    assert done.returncode == 0, done.stderr[-2000:] + done.stdout[-2000:]
    assert "Invalid action" not in done.stdout + done.stderr
    with gzip.open(out, "rt") as f:
        return json.load(f)["val"]


def _env_replay(robothor_dir: Path, episodes: list[dict], plans: dict[str, list[str]],
                agent_type: str = "deterministic", max_steps: int = 500) -> dict[str, dict]:
    """The project's env over the same episodes and actions (the challenge's aspect ratio)."""
    out = {}
    for scene in PICK:
        env = make_env(split="val", dataset_dir=str(robothor_dir), scenes=(scene,), width=64, height=48,
                       max_steps=max_steps, agent_type=agent_type, reward="sparse")
        names = list(env.action_names)
        index = env.episodes.by_id
        for e in (e for e in episodes if e["scene"] == scene):
            _, info = env.reset(options={"episode_index": index[e["id"]]})
            for action in plans[e["id"]]:
                _, _, term, trunc, info = env.step(names.index(action))
                if term or trunc:
                    break
            out[e["id"]] = info
        env.close()
    return out


def test_challenge_evaluator_matches_the_env_on_the_same_trajectories(robothor_dir, subset, tmp_path):
    data, episodes = subset
    cfg = _config(tmp_path, agentType="deterministic")  # the env replays actions exactly without noise
    # a shortest-path agent: the project's expert, its actions played back through the challenge
    expert = {}
    from objnav_data.env.policies import ExpertPolicy

    for scene in PICK:
        env = make_env(split="val", dataset_dir=str(robothor_dir), scenes=(scene,), width=64, height=48,
                       max_steps=500, agent_type="deterministic", reward="sparse")
        index = env.episodes.by_id
        for e in (e for e in episodes if e["scene"] == scene):
            env.reset(options={"episode_index": index[e["id"]]})
            policy, actions, done = ExpertPolicy(), [], False
            while not done:
                a = policy(env)
                actions.append(env.action_names[a])
                _, _, term, trunc, _ = env.step(a)
                done = term or trunc
            expert[e["id"]] = actions
        env.close()
    (tmp_path / "replay_agent.py").write_text(REPLAY_AGENT)
    plans = tmp_path / "plans.json"
    plans.write_text(json.dumps([{"target": e["object_type"], "actions": expert[e["id"]]} for e in episodes]))
    extra = {"REPLAY_PLANS": str(plans), "PYTHONPATH": str(tmp_path)}
    import ai2thor.util.metrics as thor_metrics

    for agent, n in (("replay_agent", 1), ("agents.random_agent", 2)):  # 2 worker processes for the random one
        result = _challenge(tmp_path, data, robothor_dir, cfg, agent, n, extra)
        assert sorted(result["episodes"]) == sorted(e["id"] for e in episodes)
        taken = {k: [a["action"] for a in v["actions_taken"]] for k, v in result["episodes"].items()}
        assert all(a["success"] for v in result["episodes"].values() for a in v["actions_taken"]
                   if a["action"] == "Stop")  # the LoCoBot's Stop succeeds
        ours = _env_replay(robothor_dir, episodes, taken)
        for e in episodes:
            theirs = result["episodes"][e["id"]]
            assert theirs["success"] == ours[e["id"]]["success"], (agent, e["id"])
            end = theirs["trajectory"][-1]
            assert (end["x"], end["z"]) == pytest.approx(ours[e["id"]]["position"][::2], abs=1e-9), e["id"]
        if agent == "replay_agent":
            successes = sum(v["success"] for v in result["episodes"].values())
            assert successes >= len(episodes) - 2 and result["success"] == pytest.approx(successes / len(episodes))
            # zero-length successes that only turned: the start is echoed exactly (no y drift), so
            # ai2thor's own SPL of each is 1
            still = [e for e in episodes if e["shortest_path_length"] == 0 and result["episodes"][e["id"]]["success"]
                     and "MoveAhead" not in taken[e["id"]]]
            assert still
            for e in still:
                assert thor_metrics.compute_single_spl(result["episodes"][e["id"]]["trajectory"], e["shortest_path"],
                                                       True) == 1.0


def test_challenge_runs_with_its_config_verbatim(robothor_dir, subset, tmp_path):
    """The stochastic LoCoBot of the published config, the challenge's random agent, two workers."""
    data, episodes = subset
    result = _challenge(tmp_path, data, robothor_dir, CHALLENGE / "challenge_config.yaml", "agents.random_agent", 2)
    assert sorted(result["episodes"]) == sorted(e["id"] for e in episodes)
    assert 0.0 <= result["spl"] <= result["success"] <= 1.0


def _spawned_child(queue) -> None:
    import ai2thor.controller

    c = ai2thor.controller.Controller(scene="FloorPlan_Val1_1", width=32, height=24, commit_id="abc", headless=True)
    queue.put((type(c).__mro__[1].__name__, c.last_event.metadata["sceneName"],
               c.initialization_parameters["commit_id"]))


def test_offline_context_reaches_spawned_workers(robothor_dir):
    from objnav_data.sim.offline_thor import offline_ai2thor
    import ai2thor.controller

    real = ai2thor.controller.Controller
    with offline_ai2thor(robothor_dir):
        ctx = mp.get_context("spawn")
        queue = ctx.Queue()
        p = ctx.Process(target=_spawned_child, args=(queue,))
        p.start()
        got = queue.get(timeout=120)
        p.join(timeout=30)
        here = ai2thor.controller.Controller(scene="FloorPlan_Val2_1", width=32, height=24)
        assert here.last_event.metadata["sceneName"] == "FloorPlan_Val2_1"
    assert got == ("EmbeddedController", "FloorPlan_Val1_1", "abc")
    assert ai2thor.controller.Controller is real  # restored


def test_run_mode_refuses_bad_input_in_one_line(tmp_path):
    for argv in (["run"], ["run", str(tmp_path / "missing.py")],
                 ["run", "--dataset-dir", str(tmp_path), str(Path(__file__))]):
        done = subprocess.run([sys.executable, "-m", "objnav_data.cli.thor", *argv], capture_output=True, text=True)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, (argv, done.stderr)
        assert done.stderr.startswith("objnav-thor")


def test_allenact_objectnav_tasks_and_expert_run(robothor_dir, subset, tmp_path):
    """AllenAct's ObjectNavDatasetTaskSampler makes tasks whose step loop and expert
    (ObjectNavExpertAction) run; success matches the env's on the same actions, and its optimum
    (GetShortestPath to the object) is the dataset's shortest_path_length within 15%."""
    data, episodes = subset
    train = tmp_path / "train_subset"
    with gzip.open(robothor_dir / "train" / "episodes" / "FloorPlan_Train1_1.json.gz", "rt") as f:
        write_split(train, "train", "FloorPlan_Train1_1", json.load(f)[:4])
    for folder, scenes, materials in ((data / "val", ",".join(PICK), "no"),
                                      (train / "train", "FloorPlan_Train1_1", "randomize")):
        out = tmp_path / f"allenact_{materials}.json"
        done = subprocess.run([sys.executable, "-m", "objnav_data.cli.thor", "run", "--dataset-dir", str(robothor_dir),
                               str(REPO / "tests" / "allenact_driver.py"), str(folder), scenes, str(out), materials],
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        rows = json.loads(out.read_text())
        assert all(r["materials_randomized"] == (materials == "randomize") for r in rows)
        assert sum(r["success"] for r in rows) >= 0.7 * len(rows) and all(r["expert_ok"] > 0 for r in rows)
        if materials == "no":
            assert sorted(r["id"] for r in rows) == sorted(e["id"] for e in episodes)
            taken = {r["id"]: ["Stop" if a == "End" else a for a in r["actions"]] for r in rows}
            ours = _env_replay(robothor_dir, episodes, taken, max_steps=300)  # the driver's max_steps
            for r in rows:
                assert r["success"] == ours[r["id"]]["success"], r["id"]
                if r["dataset_length"] > 0:
                    assert abs(r["optimal_distance"] - r["dataset_length"]) <= 0.15 * r["dataset_length"] + 0.05, r


def test_run_mode_module_form_and_exit_status(robothor_dir, tmp_path):
    """`objnav-thor run -m MODULE ARGS`: the module sees the embedded Controller; its exit status is returned."""
    (tmp_path / "probe_thor.py").write_text(
        "import sys, ai2thor.controller\n"
        "c = ai2thor.controller.Controller(scene=sys.argv[1], width=32, height=24, quality='Very Low')\n"
        "print(type(c).__mro__[1].__name__, c.last_event.metadata['sceneName'])\n"
        "sys.exit(int(sys.argv[2]))\n")
    done = subprocess.run([sys.executable, "-m", "objnav_data.cli.thor", "run", "--dataset-dir", str(robothor_dir),
                           "-m", "probe_thor", "FloorPlan_Val3_2", "3"], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)}, timeout=120)
    assert done.returncode == 3 and done.stdout.split() == ["EmbeddedController", "FloorPlan_Val3_2"], done.stderr
