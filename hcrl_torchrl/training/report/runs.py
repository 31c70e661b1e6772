"""The runs a report reads (finished: eval.json; unfinished: progress.json), their settings and gradient
updates, the name of each one's method and the paper's value for it."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

from omegaconf import OmegaConf

from ...constraints import constraint_method
from ..config import ADDED_KEYS
from ..run import run_config
from .paper import DEFAULTS, paper_value

__all__ = ["RANDOM", "RANDOM_NAME", "at_defaults", "base_name", "count", "find_runs", "gradient_updates",
           "method_name", "paper_mean", "paper_task", "shown_settings"]

RANDOM = "random"  # eval.json's algorithm for the random policy (training/random_baseline.py)

RANDOM_NAME = "Random (uniform)"


def _config(run_dir: Path) -> dict | None:
    """The run's config (a resumed run's later config over its first), as a plain dict; None without one."""
    cfg = run_config(run_dir)
    return None if cfg is None else OmegaConf.to_container(cfg)


def gradient_updates(cfg: dict | None, algorithm: str, frames: int) -> int | None:
    """The gradient updates a run made in its first ``frames`` env steps, counted from its config as the
    agents make them: DSAC (``SACAgent.train_on_batch``): each batch of ``frames_per_batch`` whose end reaches
    ``init_random_frames`` gives ``max(batch // frames_per_update, 1)``; PPO (``PPOAgent._fit``): each batch
    gives ``epochs`` passes of ``ceil(batch / minibatch_size)`` minibatches. None without a config."""
    if algorithm == RANDOM:
        return 0
    if cfg is None:
        return None
    per_batch = int(cfg["frames_per_batch"])
    sizes = [per_batch] * (frames // per_batch) + ([frames % per_batch] if frames % per_batch else [])
    if algorithm == "dsac":
        warmup, per_update = int(cfg["init_random_frames"]), int(cfg["frames_per_update"])
        total, seen = 0, 0
        for size in sizes:
            seen += size
            if seen >= warmup:
                total += max(size // per_update, 1)
        return total
    epochs, minibatch = int(cfg["agent"]["epochs"]), int(cfg["agent"]["minibatch_size"])
    return sum(epochs * math.ceil(size / minibatch) for size in sizes)


def _horizon(cfg: dict | None) -> int | None:
    if cfg is None:
        return None
    horizon = cfg.get("schedule_frames")
    return int(cfg["total_frames"] if horizon is None else horizon)


def _settings(record: dict, cfg: dict | None) -> None:
    """The run's settings the tables group by, from its config (eval.json keeps only some)."""
    constraint = (cfg or {}).get("constraint", {})
    record["config"] = cfg
    record["frames_per_update"] = cfg.get("frames_per_update") if cfg and record["algorithm"] == "dsac" else None
    record["schedule_frames"] = None if record["algorithm"] == RANDOM else _horizon(cfg)
    record["total_frames_cfg"] = None if cfg is None else int(cfg["total_frames"])
    record["lambda0"] = constraint.get("lambda0")
    record["beta1"] = constraint.get("lr")  # the multiplier's rate, the paper's beta1
    record["updates"] = gradient_updates(cfg, record["algorithm"], int(record["frames"]))
    # settings added since 0.1, read as a run of an earlier version (its config lacks the key) ran: the multiplier's
    # cadence (config.ADDED_KEYS), the harmonic step's rule while J_c <= d and OmniSafe's normalised objectives
    # (their behaviour before the keys existed was their default), so one method is not named two ways
    trained = cfg is not None and record["algorithm"] != RANDOM
    harmonic = trained and constraint_method(record["constraint"]).uses_rho0
    record["cadence"] = cfg.get("multiplier_cadence", ADDED_KEYS["multiplier_cadence"]) if trained else None
    record["inactive_step"] = constraint.get("inactive_step", "harmonic") if harmonic else None
    record["normalize"] = bool(constraint.get("normalize", False)) if trained else None


def _from_progress(run_dir: Path) -> dict | None:
    """The record of an unfinished run: its config and the latest evaluation of its history."""
    progress = json.loads((run_dir / "progress.json").read_text())
    if not progress["history"] or not (run_dir / "config.yaml").exists():
        return None
    cfg = OmegaConf.load(run_dir / "config.yaml")
    last = progress["history"][-1]
    return {**last, "algorithm": cfg.algorithm.name, "constraint": cfg.constraint.name, "env": cfg.env.id,
            "num_envs": cfg.env.get("num_envs", 1), "seed": cfg.seed, "rho0": cfg.rho0, "cost_limit": cfg.cost_limit,
            "history": progress["history"], "total_frames": progress["total_frames"], "partial": True}


def find_runs(paths) -> list[dict]:
    """Every run under the given run, sweep or results directories (finished: eval.json; unfinished:
    progress.json with at least one evaluation), with its settings and gradient updates."""
    runs = []
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        dirs = {p.parent for p in path.rglob("eval.json")} | {p.parent for p in path.rglob("progress.json")}
        for run_dir in sorted(dirs):
            if (run_dir / "eval.json").exists():
                record = json.loads((run_dir / "eval.json").read_text())
                record["partial"] = False
            else:
                record = _from_progress(run_dir)
                if record is None:
                    continue
            record["run_dir"] = str(run_dir)
            limit = record.get("cost_limit", 0.0)
            if isinstance(limit, (list, tuple)) or hasattr(limit, "__len__"):  # one per cost component: the tables
                record["cost_limits"] = [float(d) for d in limit]  # compare the env's own cost with the first
                record["cost_limit"] = record["cost_limits"][0]
            _settings(record, _config(run_dir))
            runs.append(record)
    if not runs:
        raise FileNotFoundError(f"no eval.json or progress.json under {[str(p) for p in paths]}: are these run, "
                                "sweep or results directories?")
    return runs


def count(n: float) -> str:
    if n >= 1e6:
        return f"{n / 1e6:.4g}M"
    if n >= 1e3:
        return f"{n / 1e3:.4g}k"
    return f"{n:.0f}"


def _features(run: dict) -> dict[str, str]:
    """The settings a method name may show (those that the runs reported together differ in)."""
    if run["algorithm"] == RANDOM:
        return {}
    out = {}
    if constraint_method(run["constraint"]).uses_rho0:
        out["rho0"] = f"rho0={run['rho0']:g}"
    if run.get("frames_per_update") is not None:
        out["fpu"] = f"fpu={run['frames_per_update']}"
    horizon, total = run.get("schedule_frames"), run.get("total_frames_cfg")
    if horizon is not None:
        out["horizon"] = "lr over total" if horizon == total else f"lr over {count(horizon)}"
    limits = run.get("cost_limits") or [run.get("cost_limit", 0.0)]  # K constraints: every limit
    out["cost_limit"] = "d=" + "/".join(f"{d:g}" for d in limits)
    if run.get("lambda0") is not None:
        out["lambda0"] = f"lambda0={run['lambda0']:g}"
    if run.get("beta1") is not None:
        out["beta1"] = f"beta1={run['beta1']:g}"
    if run.get("cadence") is not None:
        out["cadence"] = f"lambda per {run['cadence']}"
    if run.get("inactive_step") is not None:
        out["inactive_step"] = f"inactive step {run['inactive_step']}"
    if run.get("normalize") is not None:
        out["normalize"] = "normalized" if run["normalize"] else "not normalized"
    return out


def shown_settings(runs: list[dict]) -> set[str]:
    values = defaultdict(set)
    for run in runs:
        for key, label in _features(run).items():
            values[key].add(label)
    return {key for key, labels in values.items() if len(labels) > 1}


def base_name(run: dict) -> str:
    """The paper's name of the run's method (DSAC-HLag, PPO-Lag, CPO, ...; the random policy's row name)."""
    if run["algorithm"] == RANDOM:
        return RANDOM_NAME
    return constraint_method(run["constraint"]).display(run["algorithm"])


def method_name(run: dict, show=False) -> str:
    """The method's display name; ``show``: True (rho0, as before) or the set of settings to name."""
    shown = {"rho0"} if show is True else set(show or ())
    labels = [label for key, label in _features(run).items() if key in shown]
    name = base_name(run) + (f" ({', '.join(labels)})" if labels else "")
    if run.get("num_envs", 1) > 1:  # batched collection sees other data per update: a method of its own
        name += f" ({run['num_envs']} envs)"
    return name


def at_defaults(run: dict, *keys) -> bool:
    values = {"rho0": run["rho0"] if constraint_method(run["constraint"]).uses_rho0 else DEFAULTS["rho0"],
              "cost_limit": run.get("cost_limit", 0.0), "lambda0": run.get("lambda0"), "beta1": run.get("beta1")}
    return all(values[k] is None or math.isclose(values[k], DEFAULTS[k]) for k in keys)


def paper_task(run: dict) -> dict | None:
    """The paper's per-task value of the run's method (Table 6 off-policy, 7 on-policy), at its defaults only."""
    if run["algorithm"] == RANDOM or not at_defaults(run, "rho0", "cost_limit", "lambda0", "beta1"):
        return None
    table = "table6_off_policy" if run["algorithm"] == "dsac" else "table7_on_policy"
    return paper_value(table, base_name(run), run["env"])


def paper_mean(run: dict) -> dict | None:
    if run["algorithm"] == RANDOM or not at_defaults(run, "rho0", "cost_limit", "lambda0", "beta1"):
        return None
    return paper_value("table2_mean_over_10_tasks", base_name(run))
