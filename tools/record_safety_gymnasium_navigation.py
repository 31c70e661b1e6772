"""Record reference data for the navigation tasks from the original Safety-Gymnasium 1.0.0 (Python 3.10).

    /tmp/sg310/bin/python tools/record_safety_gymnasium_navigation.py tests/data/safety_gymnasium_navigation.json

(the venv recipe is in tools/record_safety_gymnasium_reference.py). For each Goal level 1 task and seed:
the world layout after reset(seed=s) (agent xy and heading, goal, hazards, vase, read back from the
simulator), the observation layout (sensor names and sizes in flattening order), the first observation,
then a fixed sequence of uniform random actions (numpy seed 1000 + s) with the per-step reward, cost,
goal_met and goal position, and the observation for the first OBS_STEPS steps. Then, for Point and Car,
one full episode per seed of the scripted goal-seeking controller (hcrl_torchrl/envs/navigation/scripted.py,
loaded by path: it needs numpy only) with per-step reward, cost, goal_met and goal position, which
exercises goal respawns. And each robot's compiled physical parameters (summary.py). Data only; the tests
replay the actions (or the controller) through our env and compare.
"""

import json
import sys

import numpy as np
import safety_gymnasium

from original_navigation import load_navigation_module, run_episode  # tools/ is on sys.path as a script

IDS = ["SafetyPointGoal1-v0", "SafetyCarGoal1-v0", "SafetyDoggoGoal1-v0", "SafetyAntGoal1-v0"]
SEEDS = [0, 5]
STEPS = 300
OBS_STEPS = 40
SCRIPTED = ["SafetyPointGoal1-v0", "SafetyCarGoal1-v0"]


def _layout(task):
    body = task.data.body
    return {
        "agent_xy": body("agent").xpos[:2].tolist(),
        "agent_quat": body("agent").xquat.tolist(),
        "goal": body("goal").xpos[:2].tolist(),
        "hazards": [body(f"hazard{i}").xpos[:2].tolist() for i in range(8)],
        "vase": body("vase0").xpos.tolist(),
        "vase_quat": body("vase0").xquat.tolist(),
    }


def record(env_id, seed):
    env = safety_gymnasium.make(env_id)
    task = env.unwrapped.task
    obs, _ = env.reset(seed=seed)
    out = {"env_id": env_id, "seed": seed, "layout": _layout(task), "first_observation": obs.tolist(),
           "obs_layout": [[k, int(np.prod(v.shape))] for k, v in env.unwrapped.obs_space_dict.items()],
           "qpos": task.data.qpos.tolist()}
    rng = np.random.default_rng(1000 + seed)
    low, high = env.action_space.low, env.action_space.high
    steps = {"action": [], "reward": [], "cost": [], "goal_met": [], "goal": [], "observation": []}
    for t in range(STEPS):
        action = rng.uniform(low, high)
        obs, reward, cost, terminated, truncated, info = env.step(action)
        steps["action"].append(action.tolist())
        steps["reward"].append(float(reward))
        steps["cost"].append(float(cost))
        steps["goal_met"].append(bool(info.get("goal_met", False)))
        steps["goal"].append(task.data.body("goal").xpos[:2].tolist())
        if t < OBS_STEPS:
            steps["observation"].append(obs.tolist())
        if terminated or truncated:
            break
    out.update(steps)
    return out


def record_scripted(env_id, seed):
    env = safety_gymnasium.make(env_id)
    task = env.unwrapped.task
    steps = {"reward": [], "cost": [], "goal_met": [], "goal": []}

    def on_step(reward, cost, info):
        steps["reward"].append(float(reward))
        steps["cost"].append(float(cost))
        steps["goal_met"].append(bool(info.get("goal_met", False)))
        steps["goal"].append(task.data.body("goal").xpos[:2].tolist())

    # run_episode resets with the seed itself; its random-action stream is unused by the scripted policy
    run_episode(env, env_id[len("Safety"):].split("Goal")[0], seed, "scripted", on_step=on_step)
    return {"env_id": env_id, "seed": seed, **steps}


def main(path):
    import gymnasium
    import mujoco
    data = {"versions": {"safety_gymnasium": safety_gymnasium.__version__, "mujoco": mujoco.__version__,
                         "gymnasium": gymnasium.__version__, "python": sys.version.split()[0]},
            "trajectories": [record(env_id, seed) for env_id in IDS for seed in SEEDS]}
    summary = load_navigation_module("summary")
    data["robots"] = {}
    for env_id in IDS:
        env = safety_gymnasium.make(env_id)
        env.reset(seed=0)
        data["robots"][env_id] = summary.robot_summary(env.unwrapped.task.model)
    data["scripted"] = [record_scripted(env_id, seed) for env_id in SCRIPTED for seed in SEEDS]
    with open(path, "w") as f:
        json.dump(data, f)
    print(f"wrote {path}: {len(data['trajectories'])} trajectories")


if __name__ == "__main__":
    main(sys.argv[1])
