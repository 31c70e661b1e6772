"""Steps/s of the original Safety-Gymnasium 1.0.0 navigation tasks (run by bench/envs.py under Python 3.10).

    <python3.10 with safety-gymnasium 1.0.0> bench/_original_navigation.py --steps 2000 SafetyPointGoal1-v0 ...

Random actions (numpy seed 0), resetting when an episode ends, resets included in the time, as in
bench/envs.py's loop for our env. Prints one JSON object {id: steps_per_s}.
"""

import argparse
import json
import time

import numpy as np
import safety_gymnasium


def steps_per_s(env_id, steps):
    env = safety_gymnasium.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.shape[0]))
    start = time.perf_counter()
    for action in actions:
        _, _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("ids", nargs="+")
    args = parser.parse_args()
    print(json.dumps({env_id: steps_per_s(env_id, args.steps) for env_id in args.ids}))
