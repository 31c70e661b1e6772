"""OmniSafe's side of bench.peer.vs_omnisafe, in one of two modes.

A plain file, run from the repository root by the Python 3.10 OmniSafe venv as a subprocess of
``python -m bench.peer.vs_omnisafe``: not a module of the suite (it imports neither hcrl_torchrl nor bench,
which do not install in that venv).

``--algo PPOLag`` (default): one PPOLag training run, timed.

    <venv>/bin/python bench/peer/omnisafe_side.py --steps 40000 --batch 4000 --epochs 10 --minibatch 64 \
        --hidden 64 64 --activation tanh --out /tmp/omnisafe_peer

Prints one JSON line: wall time, OmniSafe's own rollout and update times summed over its epochs (its
progress.csv), env steps and minibatch updates done.

``--algo SACLag``: OmniSafe's own SACLag gradient update, timed on its own replay buffer.

    <venv>/bin/python bench/peer/omnisafe_side.py --algo SACLag --updates 400 --sac-batch 256 \
        --hidden 256 256 --activation relu --out /tmp/omnisafe_peer

Builds OmniSafe's SACLag (its SafetyHopperVelocity-v1 defaults, with the given actor and critic networks,
update batch, one torch thread, cpu, cost limit 0), fills its replay buffer with ``--fill`` steps of its
own rollout with uniform random actions (the path its learn loop takes before ``start_learning_steps``),
makes its epoch counter pass ``warmup_epochs`` so that the Lagrange multiplier step runs as it does in a
long run, does ``--warmup-updates`` untimed calls of ``SACLag._update`` and then times ``--updates`` calls
(``update_iters`` is 1, so one call is one gradient update). Prints one JSON line: the timed seconds, the
counts, and what one update does, read from the model and config actually built.

Imports only OmniSafe (and what it brings).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path


def ppo_lag(args, omnisafe) -> dict:
    net = {"hidden_sizes": list(args.hidden), "activation": args.activation}
    cfgs = {
        "seed": args.seed,
        "train_cfgs": {"total_steps": args.steps, "vector_env_nums": 1, "parallel": 1, "torch_threads": 1,
                       "device": "cpu"},
        # equal work: every epoch does all its minibatch updates (no KL early stop), no observation normaliser
        "algo_cfgs": {"steps_per_epoch": args.batch, "update_iters": args.epochs, "batch_size": args.minibatch,
                      "kl_early_stop": False, "obs_normalize": False},
        "model_cfgs": {"actor": net, "critic": net},
        "logger_cfgs": {"use_wandb": False, "use_tensorboard": False, "log_dir": args.out, "save_model_freq": 10 ** 9},
        "lagrange_cfgs": {"cost_limit": 0.0},
    }
    start = time.perf_counter()
    agent = omnisafe.Agent("PPOLag", args.env, custom_cfgs=cfgs)
    setup = time.perf_counter() - start
    agent.learn()
    wall = time.perf_counter() - start - setup
    progress = sorted(Path(args.out).rglob("progress.csv"), key=lambda p: p.stat().st_mtime)[-1]
    rows = list(csv.DictReader(open(progress)))
    rollout = sum(float(r["Time/Rollout"]) for r in rows)
    update = sum(float(r["Time/Update"]) for r in rows)
    steps = int(float(rows[-1]["TotalEnvSteps"]))
    minibatches = args.epochs * (-(-args.batch // args.minibatch)) * len(rows)
    return {"wall_s": wall, "setup_s": setup, "rollout_s": rollout, "update_s": update, "env_steps": steps,
            "minibatch_updates": minibatches, "epochs": len(rows),
            "final_ep_ret": float(rows[-1].get("Metrics/EpRet", "nan")),
            "final_ep_cost": float(rows[-1].get("Metrics/EpCost", "nan"))}


def sac_lag(args, omnisafe) -> dict:
    net = {"hidden_sizes": list(args.hidden), "activation": args.activation}
    algo_cfgs = {"batch_size": args.sac_batch, "update_iters": 1, "obs_normalize": False}
    if args.policy_delay is not None:
        algo_cfgs["policy_delay"] = args.policy_delay
    cfgs = {
        "seed": args.seed,
        "train_cfgs": {"vector_env_nums": 1, "parallel": 1, "torch_threads": 1, "device": "cpu"},
        "algo_cfgs": algo_cfgs,
        "model_cfgs": {"actor": net, "critic": net},
        "logger_cfgs": {"use_wandb": False, "use_tensorboard": False, "log_dir": args.out, "save_model_freq": 10 ** 9},
        "lagrange_cfgs": {"cost_limit": 0.0},
    }
    start = time.perf_counter()
    algo = omnisafe.Agent("SACLag", args.env, custom_cfgs=cfgs).agent
    setup = time.perf_counter() - start
    acfg = algo._cfgs.algo_cfgs
    assert acfg.update_iters == 1, "one _update() call must be one gradient update"
    assert args.fill >= acfg.batch_size

    start = time.perf_counter()
    algo._env.rollout(rollout_step=args.fill, agent=algo._actor_critic, buffer=algo._buf, logger=algo._logger,
                      use_rand_action=True)
    fill = time.perf_counter() - start
    # SACLag._update steps the multiplier (on the logged mean episode cost) only once the epoch counter has
    # passed warmup_epochs: do as a long run does from then on
    algo._epoch = acfg.warmup_epochs + 1
    for _ in range(args.warmup_updates):
        algo._update()
    count = algo._update_count
    start = time.perf_counter()
    for _ in range(args.updates):
        algo._update()
    update = time.perf_counter() - start
    actor_updates = sum((count + i + 1) % acfg.policy_delay == 0 for i in range(args.updates))

    ac = algo._actor_critic
    reward_q, cost_q = len(ac.reward_critic.net_lst), len(ac.cost_critic.net_lst)
    clip = f"grad-norm clip {acfg.max_grad_norm}, " if acfg.max_grad_norm else ""
    alpha = ("alpha Adam step on log_alpha (one more no-grad actor forward)" if acfg.auto_alpha
             else f"fixed alpha {acfg.alpha}")
    notes = (
        f"one sample_batch of {acfg.batch_size}; reward critic: no-grad actor forward on next_obs (rsample, "
        f"log_prob), {reward_q} target Q forwards, {reward_q} Q forwards, MSE sum to min(target Q) - alpha*logp "
        f"backup, backward, {clip}Adam; cost critic (DDPG's): no-grad actor forward on next_obs (mean action, "
        f"no entropy), {cost_q} target Qc forward, {cost_q} Qc forward, MSE, backward, {clip}Adam; once every "
        f"{acfg.policy_delay} updates: actor forward (rsample, log_prob), {reward_q} Q + {cost_q} Qc forwards "
        f"(critics not frozen: their param grads are computed too), loss (alpha*logp - min Q + lambda*Qc)/(1+lambda), "
        f"backward, {clip}Adam, {alpha}, then polyak tau={acfg.polyak} of reward critics, cost critic and "
        f"(unused) target actor; then one Lagrange Adam step on the logged mean EpCost (after warmup_epochs)")
    return {"update_s": update, "updates": args.updates, "batch": acfg.batch_size, "reward_q_nets": reward_q,
            "cost_q_nets": cost_q, "actor_updates_per_update": 1 / acfg.policy_delay, "actor_updates": actor_updates,
            "alpha_autotune": bool(acfg.auto_alpha), "alpha": acfg.alpha, "lagrange_in_timed": algo._epoch > acfg.warmup_epochs, "policy_delay": acfg.policy_delay,
            "gamma": acfg.gamma, "polyak": acfg.polyak, "actor_lr": algo._cfgs.model_cfgs.actor.lr,
            "critic_lr": algo._cfgs.model_cfgs.critic.lr, "lambda_lr": algo._cfgs.lagrange_cfgs.lambda_lr,
            "max_grad_norm": acfg.max_grad_norm, "obs_normalize": bool(acfg.obs_normalize),
            "warmup_updates": args.warmup_updates, "fill_steps": args.fill, "setup_s": setup, "fill_s": fill,
            "notes": notes}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--algo", choices=["PPOLag", "SACLag"], default="PPOLag")
    parser.add_argument("--env", default="SafetyHopperVelocity-v1")
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per epoch (our frames_per_batch)")
    parser.add_argument("--epochs", type=int, default=10, help="passes over each batch (OmniSafe update_iters)")
    parser.add_argument("--minibatch", type=int, default=64)
    parser.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--activation", default="tanh")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="/tmp/omnisafe_peer")
    sac = parser.add_argument_group("SACLag")
    sac.add_argument("--updates", type=int, default=400, help="timed gradient updates")
    sac.add_argument("--warmup-updates", type=int, default=20, help="untimed gradient updates first")
    sac.add_argument("--sac-batch", type=int, default=256, help="replay batch per update")
    sac.add_argument("--fill", type=int, default=5000, help="random-action env steps put in the replay buffer")
    sac.add_argument("--policy-delay", type=int, default=None, help="actor update every N updates (OmniSafe's: 2)")
    args = parser.parse_args()

    import omnisafe
    import torch

    torch.set_num_threads(1)
    result = ppo_lag(args, omnisafe) if args.algo == "PPOLag" else sac_lag(args, omnisafe)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
