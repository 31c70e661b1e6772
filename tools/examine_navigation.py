"""Why a trained policy can score below the random one on a Goal task: reference policies under the runs' protocol.

Issue 26 asks that a task where no method beats random at its budget be examined. This evaluates, with the
trained runs' own evaluation (``hcrl_torchrl.training.run.evaluate``: the deterministic policy, 5 episodes of
1,000 steps on the eval env seeded ``seed + 10_000``, made afresh for each policy so that all see the same
episodes), policies whose behaviour is known:

* ``random``: uniform actions (the report's Random row);
* ``untrained_actor``: the DSAC script's actor at initialisation, deterministic (its mean action), i.e. what
  an actor that has barely moved from its start evaluates as;
* ``constant``: one fixed action, ``[0.5, 0]`` (drive ahead, no turn) for Point / Car;
* ``scripted``: the goal-seeking controller of ``hcrl_torchrl.envs.navigation.scripted`` (Point and Car), a
  lower bound on what the reward allows;
* ``trained``, with ``--run RUN_DIR``: the actor of a training run's latest checkpoint (its own config), e.g.
  a campaign run, on the same eval envs. For the run's own seed, every policy is evaluated on the episodes of
  the run's evaluation at that checkpoint (its final one, for a finished run), replayed from the eval env
  state the checkpoint holds, so the trained row reproduces that evaluation exactly; a checkpoint of an
  earlier version holds only the state after it, and then the episodes are the eval env's first (which the
  run saw at its first evaluation), as for the other seeds.

Beside TAR and cost, ``moved``: the mean over episodes of the summed absolute per-step reward, i.e. the
distance travelled towards or away from the goal (the reward is the per-step decrease of that distance, plus 1
per goal reached), so a policy that stands still shows about 0 whatever its TAR; ``length``, the mean episode length.

    python tools/examine_navigation.py [--env SafetyPointGoal1-v0] [--seeds 0 1 2] [--run RUN_DIR] [--detail]

``--detail`` adds a line per episode: return, cost, goals reached, moved, and the stays in hazards. With
``--run``, a line per logged training statistic (``logs/scalars/train/TAR.csv`` and ``cost.csv``, the
stochastic policy's training episodes) gives its mean over each ``--window`` env steps (default 10,000).

The last line is a JSON object: per policy, mean TAR, cost, moved and length over the seeds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import RandomPolicy

from hcrl_torchrl.envs import make_env
from hcrl_torchrl.envs.navigation.scripted import drive_to_goal
from hcrl_torchrl.modules import make_sac_models
from hcrl_torchrl.training import make_agent
from hcrl_torchrl.training.logs import read_scalars
from hcrl_torchrl.training.run import (EVAL_SEED_OFFSET, evaluate, evaluation_start_state, latest_checkpoint,
                                      load_checkpoint, run_config)


class _Fixed(torch.nn.Module):
    def __init__(self, action: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("action", action)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.action.expand(*observation.shape[:-1], -1)


class _Scripted(torch.nn.Module):
    def __init__(self, robot: str, sensor_dim: int) -> None:
        super().__init__()
        self.robot, self.sensor_dim = robot, sensor_dim

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        action = drive_to_goal(observation.numpy(), self.robot, self.sensor_dim)
        return torch.as_tensor(action, dtype=torch.float32)


def policies(env, env_id: str, seed: int) -> dict:
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    torch.manual_seed(seed)
    actor, _, _ = make_sac_models(obs_dim, act_dim)  # the DSAC script's defaults (the paper's 3x256 GELU)
    out = {"random": RandomPolicy(env.full_action_spec), "untrained_actor": actor}
    robot = next((r for r in ("Point", "Car") if f"Safety{r}Goal" in env_id), None)
    if robot is not None:
        constant = torch.tensor([0.5, 0.0] if robot == "Point" else [0.5, 0.5])
        out["constant"] = TensorDictModule(_Fixed(constant), ["observation"], ["action"])
        sensor_dim = env.worlds[0].unwrapped.sensor_dim  # the GoalEnv's own count (the lidars come after it)
        out["scripted"] = TensorDictModule(_Scripted(robot, sensor_dim), ["observation"], ["action"])
    return out


def trained_actor(run_dir: Path, env, env_id: str):
    """(the deterministic actor of the run's latest checkpoint, built from the run's own config; the run's
    seed; the eval env state its evaluation at that checkpoint started from, or None). Refused (named) for a
    run of another task, and for a run with env transforms, whose actor sees transformed observations that
    this tool's plain eval env would not give it."""
    found, cfg = latest_checkpoint(run_dir), run_config(run_dir)
    if found is None or cfg is None:
        raise SystemExit(f"--run {run_dir}: no checkpoint there (or no config.yaml beside it)")
    if cfg.env.id != env_id:
        raise SystemExit(f"--run {run_dir} trained on {cfg.env.id}, not on --env {env_id}")
    if cfg.get("transform"):
        raise SystemExit(f"--run {run_dir} used env transforms {list(cfg.transform)}: not supported here")
    agent = make_agent(cfg, cfg.algorithm.name, env, torch.device("cpu"))
    state = load_checkpoint(found[0])
    agent.load_state_dict(state["agent"])
    return agent.policy, cfg.seed, evaluation_start_state(state)


def episode_detail(rollout) -> dict:
    """One evaluation episode: its return and cost, the goals reached (steps paying the goal bonus), the distance
    moved along the goal direction, and its stays in hazards (runs of consecutive costly steps: how many, the
    longest, the first costly step or -1)."""
    reward = rollout["next", "reward"].flatten()
    costly = (rollout["next", "cost"].flatten() > 0).tolist()
    stays, current = [], 0
    for step in costly + [False]:
        if step:
            current += 1
        elif current:
            stays.append(current)
            current = 0
    return {"return": float(reward.sum()), "cost": int(sum(costly)), "goals": int((reward > 0.5).sum()),
            "moved": float(reward.abs().sum()), "hazard_entries": len(stays),
            "longest_stay": max(stays, default=0), "first_cost_step": costly.index(True) if any(costly) else -1}


def training_windows(run_dir: Path, window: int) -> dict[str, list[tuple[int, float]]]:
    """Per training statistic the run logged (TAR, cost), its mean over each ``window`` env steps, keyed by the
    window's end: the frames ``(end - window, end]``; windows without a logged value are left out."""
    out = {}
    for name in ("TAR", "cost"):
        logged = read_scalars(run_dir, f"train/{name}")
        if logged is None:
            continue
        ends = sorted({-(-frames // window) * window for frames in logged})
        out[name] = [(end, float(np.mean([v for frames, v in logged.items() if end - window < frames <= end])))
                     for end in ends]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyPointGoal1-v0")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--run", type=Path, default=None, help="a training run directory: also its trained actor")
    parser.add_argument("--detail", action="store_true", help="one line per episode (episode_detail) for each policy")
    parser.add_argument("--window", type=int, default=10_000, help="env steps per mean of the training episodes")
    args = parser.parse_args()
    if args.window < 1:
        parser.error(f"--window must be at least 1 env step, got {args.window}")
    rows: dict[str, list] = {}
    trained = None
    if args.run is not None:  # loaded once: the same actor for every seed
        env = make_env(args.env, seed=EVAL_SEED_OFFSET)
        trained = trained_actor(args.run, env, args.env)
        env.close()
        for name, means in training_windows(args.run, args.window).items():
            print(f"training episodes' {name}, mean per {args.window:,} env steps (window end: mean): "
                  + ", ".join(f"{end:,}: {mean:.2f}" for end, mean in means))
    for seed in args.seeds:
        env = make_env(args.env, seed=seed + EVAL_SEED_OFFSET)
        candidates, start = policies(env, args.env, seed), None
        env.close()
        if trained is not None:
            candidates["trained"], run_seed, run_start = trained
            start = run_start if seed == run_seed else None
        print(f"{args.env} seed {seed}: episodes of "
              + ("the run's evaluation at its checkpoint" if start is not None else "the eval env's first evaluation"))
        for name, policy in candidates.items():
            env = make_env(args.env, seed=seed + EVAL_SEED_OFFSET)  # every policy sees the same episodes
            if start is not None:
                env.load_world_state(start)
            torch.manual_seed(seed)
            rollouts: list = []
            result = evaluate(policy, env, args.episodes, rollouts=rollouts)
            details = [episode_detail(r) for r in rollouts]
            result["moved"] = float(np.mean([d["moved"] for d in details]))
            result["length"] = float(np.mean([r.shape[0] for r in rollouts]))
            rows.setdefault(name, []).append(result)
            print(f"{args.env} seed {seed} {name:16s} TAR {result['TAR']:7.2f} ± {result['TAR_std']:5.2f}  "
                  f"cost {result['cost']:6.1f}  moved {result['moved']:6.2f}  length {result['length']:6.0f}", flush=True)
            if args.detail:
                for k, detail in enumerate(details):
                    shown = {key: round(v, 2) if isinstance(v, float) else v for key, v in detail.items()}
                    print(f"    episode {k}: {json.dumps(shown)}")
            env.close()
    summary = {name: {key: round(float(np.mean([r[key] for r in results])), 2) for key in ("TAR", "cost", "moved", "length")}
               for name, results in rows.items()}
    print(json.dumps({"env": args.env, "seeds": args.seeds, "episodes": args.episodes, **summary}))


if __name__ == "__main__":
    main()
