"""Checks a training config before anything runs: bad input fails here, with the value and what is accepted."""

from __future__ import annotations

import warnings

from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from ..cadence import CADENCES
from ..constraints import constraint_method
from ..envs import available_envs
from ..modules import ACTIVATIONS
from .components import check_components
from ..validation import check_bool, check_choice, check_number

__all__ = ["ADDED_KEYS", "DEPRECATED_KEYS", "check_config", "migrate_deprecated_keys"]

# keys added since 0.1 whose behaviour before them was not their default: the value that reproduces a run of an
# earlier version (its config.yaml lacks the key). Resuming one with another value is refused as a change
# (run._config_changes), and an agent built from such a config takes these values (ActorRule.from_cfg)
ADDED_KEYS = {"multiplier_cadence": "batch", "cost_window": 0}

# keys of earlier versions -> where the value lives now (read with a FutureWarning for one release)
DEPRECATED_KEYS = {"agent.batch_size": "replay_buffer.batch_size",
                   "agent.buffer_size": "replay_buffer.storage.max_size"}


def migrate_deprecated_keys(cfg: DictConfig, *, warn: bool = True) -> DictConfig:
    """Move each set deprecated key's value to its new place (in place; the old key is left null)."""
    for old, new in DEPRECATED_KEYS.items():
        value = OmegaConf.select(cfg, old)
        if value is None:
            continue
        if warn:
            warnings.warn(f"{old}={value!r} is deprecated and will be removed; use {new}={value!r}", FutureWarning,
                          stacklevel=2)
        with open_dict(cfg):
            OmegaConf.update(cfg, new, value, force_add=True)
            OmegaConf.update(cfg, old, None)
    return cfg


def _number(cfg, key, *, low=None, high=None, low_open=False, high_open=False, integer=False):
    value = cfg[key] if not isinstance(key, tuple) else cfg[key[0]][key[1]]
    name = key if isinstance(key, str) else ".".join(key)
    return check_number(name, value, low=low, high=high, low_open=low_open, high_open=high_open, integer=integer,
                        type_error=ValueError)


def check_config(cfg: DictConfig, algorithm: str | None = None) -> None:
    """Validate the keys every training script shares (raises ValueError naming the key)."""
    _number(cfg, "rho0", low=0.0, high=1.0, high_open=True)
    if isinstance(cfg.cost_limit, ListConfig):  # one limit per cost component
        for k, limit in enumerate(cfg.cost_limit):
            check_number(f"cost_limit[{k}]", limit, low=0.0, type_error=ValueError)
    else:
        _number(cfg, "cost_limit", low=0.0)
    _number(cfg, "seed", low=0, integer=True)
    _number(cfg, "total_frames", low=0, low_open=True, integer=True)
    if cfg.get("schedule_frames") is not None:
        _number(cfg, "schedule_frames", low=0, low_open=True, integer=True)
    constraint_method(cfg.constraint.name).check(cfg.constraint, algorithm)
    if cfg.env.id not in available_envs():
        raise ValueError(f"unknown env id {cfg.env.id!r}; available: {', '.join(available_envs())}")
    _number(cfg, ("env", "num_envs"), low=1, integer=True)
    check_choice("env.backend", cfg.env.get("backend", "native"), ("native", "safety-gymnasium"))
    check_choice("logger.backend", cfg.logger.backend, ("csv", "wandb", "none"))
    if cfg.logger.backend == "wandb":
        check_choice("logger.mode", cfg.logger.mode, ("offline", "online", "disabled"))
    for key in ("eval_every", "checkpoint_every", "frames_per_batch"):
        _number(cfg, key, low=0, low_open=True, integer=True)
    _number(cfg, "eval_episodes", low=1, integer=True)
    _check_agent(cfg)
    for key in ("frames_per_update", "init_random_frames"):
        if key in cfg:
            _number(cfg, key, low=1 if key == "frames_per_update" else 0, integer=True)
    if "multiplier_warmup" in cfg:
        check_bool("multiplier_warmup", cfg.multiplier_warmup, type_error=ValueError)
    if "multiplier_cadence" in cfg:
        check_choice("multiplier_cadence", cfg.multiplier_cadence, CADENCES)
    if "cost_window" in cfg:
        _number(cfg, "cost_window", low=0, integer=True)
    if cfg.get("stop_at") is not None:
        _number(cfg, "stop_at", low=0)
    check_components(cfg, algorithm)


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
        if cfg.agent.get(key) is not None:
            _number(cfg, ("agent", key), low=low, high=high, low_open=low_open, integer=integer)
    cells = cfg.agent.get("num_cells")
    if cells is not None and (isinstance(cells, (str, int)) or not len(cells)
                              or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in cells)):
        raise ValueError(f"agent.num_cells must be a non-empty list of positive integers, got {cells!r}")
    if "critic" in cfg.agent:
        check_choice("agent.critic", cfg.agent.critic, ("dsac-t", "sac"))
    if cfg.agent.get("num_cost_qvalue_nets") is not None:
        _number(cfg, ("agent", "num_cost_qvalue_nets"), low=1, integer=True)
    for key in ("compile", "functional", "cudagraphs"):
        if key in cfg.agent:
            check_bool(f"agent.{key}", cfg.agent[key], type_error=ValueError)
    if cfg.agent.get("cudagraphs") and not cfg.agent.get("compile"):  # (PPOSettings refuses it too)
        raise ValueError("agent.cudagraphs=true captures the compiled minibatch step: it needs agent.compile=true "
                         "(got agent.compile=false)")
    if "activation" in cfg.agent:
        check_choice("agent.activation", cfg.agent.activation, tuple(ACTIVATIONS))
