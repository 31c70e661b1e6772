"""The workloads several benches time: the paper's SAC-style actor step, the scripts' configs, replayed and
on-policy SafetyHopperVelocity-v1 batches."""

from __future__ import annotations

import torch
from torch import nn

from bench.common import CONF

#: the twin-Q SAC at OmniSafe SACLag's layout (bench.peer.vs_omnisafe's SAC-Lag): overrides of conf/dsac_hlag.yaml
SAC_2X256 = ("agent.critic=sac", "agent.num_cells=[256,256]", "agent.activation=relu")


def config(name: str, constraint: str, *overrides):
    """The script config ``conf/<name>.yaml`` composed with ``constraint=<constraint>``, ``device=cpu`` and
    ``overrides``."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=name, overrides=[f"constraint={constraint}", "device=cpu", *overrides])


def mlp(n_in: int, n_out: int, width: int = 256, depth: int = 3) -> nn.Sequential:
    """``depth`` hidden GELU layers of ``width`` (the paper's networks at the defaults)."""
    layers, size = [], n_in
    for _ in range(depth):
        layers += [nn.Linear(size, width), nn.GELU()]
        size = width
    return nn.Sequential(*layers, nn.Linear(size, n_out))


def _sac_actor_losses(actor, obs, q_r, alpha, costs):
    """``losses()``: SAC's reward actor loss and ``costs(sa, action)`` on one reparametrised action of ``actor``
    at ``obs`` (the losses share the forward)."""

    def losses():
        loc, log_std = actor(obs).chunk(2, -1)
        std = log_std.clamp(-20, 0.5).exp()
        pre = loc + std * torch.randn_like(loc)
        act = torch.tanh(pre)
        log_prob = (torch.distributions.Normal(loc, std).log_prob(pre) - torch.log1p(-act.pow(2) + 1e-6)).sum(-1)
        sa = torch.cat([obs, act], -1)
        return (alpha * log_prob - q_r(sa).squeeze(-1)).mean(), costs(sa, act)

    return losses


def sac_actor_step(obs_dim: int = 17, act_dim: int = 6, batch: int = 256, *, two_costs: bool = False):
    """(actor, losses, lambda): the paper's actor (3x256 GELU, tanh-Gaussian head) with frozen 3x256 reward and
    cost critics; ``losses()`` gives SAC's reward and cost actor losses on one reparametrised action (the two
    losses share the forward). ``two_costs``: (actor, losses, losses2, lambda2), ``losses2()`` the same reward loss
    with a (2,) vector of cost losses on the same actor, critics and observations: the same cost critic's and a
    second frozen critic's plus the action's energy, with multipliers ``lambda2`` (2,)."""
    torch.manual_seed(0)
    actor = mlp(obs_dim, 2 * act_dim)
    q_r, q_c = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    obs = torch.randn(batch, obs_dim)
    q_c2 = mlp(obs_dim + act_dim, 1) if two_costs else None
    for p in [*q_r.parameters(), *q_c.parameters(), *(q_c2.parameters() if two_costs else ())]:
        p.requires_grad_(False)  # the critics are frozen during the actor update, as in SAC
    lam, alpha = torch.tensor(0.5), 0.2
    losses = _sac_actor_losses(actor, obs, q_r, alpha, lambda sa, act: q_c(sa).squeeze(-1).mean())
    if not two_costs:
        return actor, losses, lam
    losses2 = _sac_actor_losses(actor, obs, q_r, alpha, lambda sa, act: torch.stack(
        (q_c(sa).squeeze(-1).mean(), (act.pow(2).sum(-1) + q_c2(sa).squeeze(-1)).mean())))
    return actor, losses, losses2, torch.stack((lam, 0.5 * lam + 0.1))


def plain_step(losses, lam, optimizer):
    """The plain Lagrangian step on ``losses()`` (e.g. :func:`sac_actor_step`'s): ``optimizer.zero_grad()``,
    ``(L_r + lambda L_c).backward()``, ``optimizer.step()``."""

    def step():
        loss_r, loss_c = losses()
        optimizer.zero_grad()
        (loss_r + lam * loss_c).backward()
        optimizer.step()

    return step


def hopper_env(num_envs: int = 4):
    from hcrl_torchrl.envs import make_env

    return make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)


def replay_batches(env, count: int = 8) -> list:
    """``count`` replay batches (conf/dsac_hlag.yaml's buffer, batch 256) of 2,000 random transitions of
    ``env`` (a 4-env Hopper: 500 steps each)."""
    from hcrl_torchrl.training import make_replay_buffer

    data = env.rollout(500, break_when_any_done=False).reshape(-1)
    buffer = make_replay_buffer(config("dsac_hlag", "lag"), torch.device("cpu"))
    buffer.extend(data)
    return [buffer.sample() for _ in range(count)]


def on_policy_batch(env, policy, steps: int = 512):
    """``steps`` steps of ``env`` under ``policy`` with its log-probabilities (random exploration, no grad): on a
    4-env Hopper, [4, 512], 2,048 frames."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(steps, policy, break_when_any_done=False)
