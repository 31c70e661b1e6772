"""Checks a training config before anything runs: bad input fails here, with the value and what is accepted."""

from __future__ import annotations

import math

from omegaconf import DictConfig

from ..envs import available_envs

__all__ = ["CONSTRAINTS", "check_config"]

#: constraint handling: none (unconstrained), lag (naive Lagrangian), pid (PID Lagrangian), hlag (harmonic);
#: on-policy only: rcpo (reward penalty), ipo (log barrier), cpo (trust-region projection)
CONSTRAINTS = ("none", "lag", "pid", "hlag", "rcpo", "ipo", "cpo")
ON_POLICY_ONLY = ("rcpo", "ipo", "cpo")


def _number(cfg, key, *, low=None, high=None, low_open=False, high_open=False, integer=False):
    value = cfg[key] if not isinstance(key, tuple) else cfg[key[0]][key[1]]
    name = key if isinstance(key, str) else ".".join(key)
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or (not integer and not math.isfinite(value)):
        raise ValueError(f"{name} must be {'an integer' if integer else 'a finite number'}, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and (value >= high if high_open else value > high):
        raise ValueError(f"{name} must be {'<' if high_open else '<='} {high}, got {value!r}")
    return value


def check_config(cfg: DictConfig, algorithm: str | None = None) -> None:
    """Validate the keys every training script shares (raises ValueError naming the key)."""
    _number(cfg, "rho0", low=0.0, high=1.0, high_open=True)
    _number(cfg, "cost_limit", low=0.0)
    _number(cfg, "seed", low=0, integer=True)
    _number(cfg, "total_frames", low=0, low_open=True, integer=True)
    if cfg.constraint.name not in CONSTRAINTS:
        raise ValueError(f"constraint must be one of {CONSTRAINTS}, got {cfg.constraint.name!r}")
    if algorithm == "dsac" and cfg.constraint.name in ON_POLICY_ONLY:
        raise ValueError(f"constraint={cfg.constraint.name} is an on-policy baseline: use ppo_hlag.py")
    if cfg.env.id not in available_envs():
        raise ValueError(f"unknown env id {cfg.env.id!r}; available: {', '.join(available_envs())}")
    _number(cfg, ("env", "num_envs"), low=1, integer=True)
    if cfg.env.get("backend", "native") not in ("native", "safety-gymnasium"):
        raise ValueError(f"env.backend must be native or safety-gymnasium, got {cfg.env.backend!r}")
    _number(cfg, ("constraint", "lambda0"), low=0.0)
    _number(cfg, ("constraint", "lr"), low=0.0, low_open=True)
    if not isinstance(cfg.constraint.adaptive_rho, bool):
        raise ValueError(f"constraint.adaptive_rho must be true or false, got {cfg.constraint.adaptive_rho!r}")
    if cfg.logger.backend not in ("csv", "wandb", "none"):
        raise ValueError(f"logger.backend must be csv, wandb or none, got {cfg.logger.backend!r}")
    if cfg.logger.backend == "wandb" and cfg.logger.mode not in ("offline", "online", "disabled"):
        raise ValueError(f"logger.mode must be offline, online or disabled, got {cfg.logger.mode!r}")
    for key in ("eval_every", "checkpoint_every", "frames_per_batch"):
        _number(cfg, key, low=0, low_open=True, integer=True)
    _number(cfg, "eval_episodes", low=1, integer=True)
    _check_agent(cfg)
    for key in ("frames_per_update", "init_random_frames"):
        if key in cfg:
            _number(cfg, key, low=1 if key == "frames_per_update" else 0, integer=True)
    if "multiplier_warmup" in cfg and not isinstance(cfg.multiplier_warmup, bool):
        raise ValueError(f"multiplier_warmup must be true or false, got {cfg.multiplier_warmup!r}")
    if cfg.get("stop_at") is not None:
        _number(cfg, "stop_at", low=0)


# the agent keys every script shares or one of them has: (low, high, open at low, integer); missing keys pass
_AGENT_NUMBERS = {
    "gamma": (0.0, 1.0, False, False), "lmbda": (0.0, 1.0, False, False), "tau": (0.0, 1.0, True, False),
    "batch_size": (1, None, False, True), "buffer_size": (1, None, False, True), "policy_delay": (1, None, False, True),
    "epochs": (1, None, False, True), "minibatch_size": (1, None, False, True), "clip_epsilon": (0.0, None, True, False),
    "entropy_coeff": (0.0, None, False, False), "actor_lr": (0.0, None, True, False),
    "actor_lr_end": (0.0, None, False, False), "critic_lr": (0.0, None, True, False),
    "critic_lr_end": (0.0, None, False, False), "alpha_lr": (0.0, None, True, False),
}


def _check_agent(cfg: DictConfig) -> None:
    """agent.*: numbers in range, integers where counts, num_cells a non-empty list of positive integers."""
    for key, (low, high, low_open, integer) in _AGENT_NUMBERS.items():
        if key in cfg.agent:
            _number(cfg, ("agent", key), low=low, high=high, low_open=low_open, integer=integer)
    cells = cfg.agent.get("num_cells")
    if cells is not None and (isinstance(cells, (str, int)) or not len(cells)
                              or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in cells)):
        raise ValueError(f"agent.num_cells must be a non-empty list of positive integers, got {cells!r}")
    if "critic" in cfg.agent and cfg.agent.critic not in ("dsac-t", "sac"):
        raise ValueError(f"agent.critic must be dsac-t or sac, got {cfg.agent.critic!r}")
