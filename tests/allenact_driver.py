"""Drive AllenAct's RoboTHOR ObjectNav task sampler, tasks and expert (allenact-plugins 0.5.4,
unmodified), as its experiment configs do; run by tests/test_thor_clients.py under `objnav-thor run`.

python allenact_driver.py SCENE_DIR SCENE[,SCENE...] OUT.json randomize|no
"""
import json
import sys

import gym
from allenact_plugins.ithor_plugin.ithor_sensors import GoalObjectTypeThorSensor
from allenact_plugins.robothor_plugin.robothor_sensors import RGBSensorRoboThor
from allenact_plugins.robothor_plugin.robothor_task_samplers import ObjectNavDatasetTaskSampler

scene_dir, scenes, out = sys.argv[1], sys.argv[2].split(","), sys.argv[3]
TYPES = sorted(["AlarmClock", "Apple", "BaseballBat", "BasketBall", "Bowl", "GarbageCan", "HousePlant", "Laptop",
                "Mug", "SprayBottle", "Television", "Vase"])
sampler = ObjectNavDatasetTaskSampler(
    scenes=scenes, scene_directory=scene_dir,
    sensors=[RGBSensorRoboThor(width=80, height=60, uuid="rgb_lowres"), GoalObjectTypeThorSensor(object_types=TYPES)],
    max_steps=300,
    env_args=dict(width=160, height=120, fieldOfView=63.453048374758716, visibilityDistance=1.0, x_display=":0",
                  headless=True, renderInstanceSegmentation=False, agentType="deterministic"),
    action_space=gym.spaces.Discrete(6),
    rewards_config=dict(step_penalty=-0.01, goal_success_reward=10.0, failed_stop_reward=0.0, shaping_weight=1.0),
    seed=0, loop_dataset=False, randomize_materials_in_training=sys.argv[4] == "randomize")
rows = []
while (task := sampler.next_task()) is not None:
    obs = task.get_observations()
    assert obs["rgb_lowres"].shape == (60, 80, 3), obs["rgb_lowres"].shape
    rewards, expert_ok = [], []
    while not task.is_done():
        action, ok = task.query_expert()
        expert_ok.append(ok)
        rewards.append(task.step(action).reward)
    m = task.metrics()
    rows.append({"id": task.task_info["id"], "success": bool(m["success"]), "spl": float(m["spl"]),
                 "optimal_distance": float(task.optimal_distance), "dataset_length": task.task_info["distance_to_target"],
                 "steps": m["ep_length"], "expert_ok": sum(expert_ok), "actions": task.task_info["taken_actions"],
                 "materials_randomized": task.task_info["materials_randomized"], "reward": sum(rewards)})
sampler.close()
json.dump(rows, open(out, "w"))
print(f"AllenAct: {len(rows)} tasks, success {sum(r['success'] for r in rows) / len(rows):.3f}")
