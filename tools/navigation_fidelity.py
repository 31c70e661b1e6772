"""Statistical fidelity of the native Goal level 1 tasks: the same episodes on ours and on the original.

    python tools/navigation_fidelity.py [--episodes 10] [--original-python /tmp/sg310/bin/python]

For each task, ``--episodes`` episodes of the uniform random policy (episode i: reset(seed=i), actions from
numpy.random.default_rng(10_000 + i)) and, for Point and Car, of the scripted goal-seeking controller
(hcrl_torchrl/envs/navigation/scripted.py), run by the same function (tools/original_navigation.py's
``run_episode``) on our ``GoalEnv`` here and on Safety-Gymnasium 1.0.0 under ``--original-python`` (a
Python 3.10 venv; recipe in docs/envs.md). Prints per-episode return, cost, length and goals side by side,
then per task the means and standard deviations and Welch's t statistic of the difference in means; the
last line is a JSON object of the per-task summaries.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys

from original_navigation import run_episode  # tools/ is on sys.path when run as a script

from hcrl_torchrl.envs import NAVIGATION_TASKS, GoalEnv

_HERE = pathlib.Path(__file__).resolve().parent


def _stats(values: list[float]) -> tuple[float, float]:
    mean = sum(values) / len(values)
    var = sum((v - mean) ** 2 for v in values) / max(1, len(values) - 1)
    return mean, math.sqrt(var)


def _welch_t(a: list[float], b: list[float]) -> float | None:
    (ma, sa), (mb, sb) = _stats(a), _stats(b)
    se = math.sqrt(sa ** 2 / len(a) + sb ** 2 / len(b))
    return None if se == 0 else (ma - mb) / se


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--original-python", default=os.environ.get("HCRL_SAFETY_GYMNASIUM_PYTHON",
                                                                    "/tmp/sg310/bin/python"))
    parser.add_argument("--ids", nargs="*", default=sorted(NAVIGATION_TASKS))
    args = parser.parse_args()
    if not pathlib.Path(args.original_python).exists():
        sys.exit(f"no Python with safety-gymnasium 1.0.0 at {args.original_python!r} (see docs/envs.md)")
    summary = {}
    for policy in ("random", "scripted"):
        ids = [i for i in args.ids if policy == "random" or NAVIGATION_TASKS[i].robot in ("Point", "Car")]
        if not ids:
            continue
        run = subprocess.run([args.original_python, str(_HERE / "original_navigation.py"), "episodes",
                              "--episodes", str(args.episodes), "--policy", policy, *ids],
                             capture_output=True, text=True, check=True)
        original = json.loads(run.stdout.strip().splitlines()[-1])
        for env_id in ids:
            robot = NAVIGATION_TASKS[env_id].robot
            ours = [run_episode(GoalEnv(robot), robot, seed, policy) for seed in range(args.episodes)]
            theirs = original[env_id]
            print(f"\n{env_id}, {policy} policy ({args.episodes} episodes)")
            print("seed | return ours | return original | cost ours | cost original | length ours / orig | "
                  "goals ours / orig")
            for seed, (a, b) in enumerate(zip(ours, theirs)):
                print(f"{seed:4d} | {a['return']:11.3f} | {b['return']:15.3f} | {a['cost']:9.0f} | {b['cost']:13.0f} | "
                      f"{a['length']:5d} / {b['length']:5d} | {a['goals']:3d} / {b['goals']:3d}")
            row = {}
            for key in ("return", "cost", "length", "goals"):
                xa, xb = [e[key] for e in ours], [e[key] for e in theirs]
                (ma, sa), (mb, sb) = _stats(xa), _stats(xb)
                t = _welch_t(xa, xb)
                row[key] = {"ours": [round(ma, 3), round(sa, 3)], "original": [round(mb, 3), round(sb, 3)],
                            "welch_t": None if t is None else round(t, 2)}
                print(f"  {key:7s} ours {ma:9.3f} +- {sa:8.3f}   original {mb:9.3f} +- {sb:8.3f}   "
                      f"Welch t {'n/a' if t is None else f'{t:+.2f}'}")
            summary[f"{env_id}/{policy}"] = row
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
