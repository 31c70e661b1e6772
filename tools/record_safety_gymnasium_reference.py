"""Record reference trajectories from the original Safety-Gymnasium 1.0.0 (run under Python 3.10).

    PYENV_VERSION=3.10.13 python3.10 -m venv /tmp/sg310 && /tmp/sg310/bin/pip install "numpy<2" \
        gymnasium==0.28.1 mujoco==2.3.3 jinja2 markupsafe xmltodict pyyaml imageio && \
        /tmp/sg310/bin/pip install --no-deps gymnasium-robotics==1.2.2 safety-gymnasium==1.0.0 pettingzoo==1.23.1
    /tmp/sg310/bin/python tools/record_safety_gymnasium_reference.py tests/data/safety_gymnasium_velocity.json

For each velocity task and seed: the first observation of reset(seed=s), then a fixed sequence of uniform
random actions (numpy seed 1000 + s) and the per-step reward, cost, terminated and observation.
The file is data only; tests/test_envs.py replays the actions through make_env and compares.
"""

import json
import sys

import numpy as np
import safety_gymnasium

IDS = ["SafetySwimmerVelocity-v1", "SafetyHalfCheetahVelocity-v1", "SafetyHopperVelocity-v1",
       "SafetyWalker2dVelocity-v1", "SafetyAntVelocity-v1", "SafetyHumanoidVelocity-v1"]
SEEDS = [0, 7]
STEPS = 60


def record(env_id, seed):
    env = safety_gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(1000 + seed)
    low, high = env.action_space.low, env.action_space.high
    steps = {"action": [], "reward": [], "cost": [], "terminated": [], "observation": []}
    first = obs.tolist()
    for _ in range(STEPS):
        action = rng.uniform(low, high).astype(np.float32)
        obs, reward, cost, terminated, truncated, info = env.step(action)
        steps["action"].append(action.tolist())
        steps["reward"].append(float(reward))
        steps["cost"].append(float(cost))
        steps["terminated"].append(bool(terminated))
        steps["observation"].append(obs.tolist())
        if terminated or truncated:
            break
    return {"env_id": env_id, "seed": seed, "first_observation": first, **steps}


def main(path):
    import mujoco, gymnasium  # noqa: E401
    data = {"versions": {"safety_gymnasium": safety_gymnasium.__version__, "mujoco": mujoco.__version__,
                         "gymnasium": gymnasium.__version__, "python": sys.version.split()[0]},
            "trajectories": [record(env_id, seed) for env_id in IDS for seed in SEEDS]}
    with open(path, "w") as f:
        json.dump(data, f)
    print(f"wrote {path}: {len(data['trajectories'])} trajectories")


if __name__ == "__main__":
    main(sys.argv[1])
