"""What every training script shares: the run directory, resuming, logging, evaluation and checkpoints."""

from __future__ import annotations

import fcntl
import io
import json
import math
import os
import pickle
import random
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from ..constraints import constraint_method
from ..envs import make_env, resolve_device
from ..objectives.common import finished_episode_cost
from ..state import global_rng_state, set_global_rng_state
from .components import (collects_in_workers, eval_transforms, make_training_env, sync_eval_transforms,
                         worker_env_factory)
from .config import ADDED_KEYS, check_config, migrate_deprecated_keys

__all__ = ["Run", "evaluate", "run_config"]

CHECKPOINTS = "checkpoints"  # one directory per checkpoint: state.pt and replay_buffer/, written as a unit
POINTER = "checkpoint.json"  # {"latest": "checkpoints/<name>"}: replaced atomically once a unit is complete
CHECKPOINT = "checkpoint.pt"  # the layout of earlier versions (state file and replay_buffer/ in the run dir)
PROGRESS = "progress.json"  # frames reached and the eval history so far, written with every checkpoint
# keys a resumed run may change: the budget, run control, logging, and how the same updates are executed
# (agent.compile; agent.functional, whose checkpoints load under either setting)
_RESUMABLE_CHANGES = ("total_frames", "resume", "stop_at", "progress_bar", "logger.", "agent.compile",
                      "agent.functional")


EVAL_SEED_OFFSET = 10_000  # a run with seed s evaluates on an env seeded s + EVAL_SEED_OFFSET
# a checkpoint's "envs" entry holding the eval env's state as the run's latest evaluation began (native envs):
# loaded into an eval env, the next evaluation sees exactly that evaluation's episodes
EVAL_START_STATE = "eval_at_latest_evaluation"


def run_config(run_dir: Path) -> DictConfig | None:
    """The config a run directory ran with: its ``config.yaml``, with a resumed session's ``config_resumed.yaml``
    over it (the budget a resume extended); None without a config."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").exists():
        return None
    cfg = OmegaConf.load(run_dir / "config.yaml")
    if (run_dir / "config_resumed.yaml").exists():
        cfg = OmegaConf.merge(cfg, OmegaConf.load(run_dir / "config_resumed.yaml"))
    return cfg


def evaluation_start_state(checkpoint: dict) -> dict | None:
    """The eval env state the run's evaluation at (or, made by ``finish``, right after) a loaded checkpoint
    started from, so that loading it into an eval env replays that evaluation's episodes; None when the
    checkpoint does not hold it (an earlier version, or envs that cannot be snapshot). The loop evaluates, then
    checkpoints: when the latest evaluation is at the checkpoint's frames, the state saved as it began;
    otherwise the next evaluation starts from the eval env's state as saved."""
    envs, history = checkpoint.get("envs") or {}, checkpoint.get("history") or []
    if history and history[-1]["frames"] == checkpoint["frames"]:
        return envs.get(EVAL_START_STATE)
    return envs.get("eval")


def has_checkpoint(run_dir: Path) -> bool:
    return (Path(run_dir) / POINTER).exists() or (Path(run_dir) / CHECKPOINT).exists()


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path] | None:
    """(state file, replay-buffer directory) of the run's latest complete checkpoint, or None."""
    run_dir = Path(run_dir)
    pointer = run_dir / POINTER
    if pointer.exists():
        try:
            unit = run_dir / json.loads(pointer.read_text())["latest"]
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{pointer} is not a checkpoint pointer ({err}); the checkpoints are in "
                             f"{run_dir / CHECKPOINTS}") from None
        if not (unit / "state.pt").exists():
            raise ValueError(f"{pointer} points to {unit}, which holds no state.pt")
        return unit / "state.pt", unit / "replay_buffer"
    if (run_dir / CHECKPOINT).exists():
        return run_dir / CHECKPOINT, run_dir / "replay_buffer"
    return None


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _replace_whole(path: Path, data: bytes) -> None:
    """``path`` holds ``data`` whole, or its previous content: a kill at any moment leaves no partial file."""
    tmp = path.with_name(path.name + ".tmp")
    _write_synced(tmp, data)
    os.replace(tmp, path)


def _config_changes(old: DictConfig, new: DictConfig) -> list[str]:
    """``key: old -> new`` for every leaf that differs, other than the budget, logging and run control. Keys the
    run's config does not have (added by a later version of the library) take their defaults and pass, except
    :data:`ADDED_KEYS`, which count at the value that reproduces the earlier version's behaviour; and so
    do the keys an earlier version carried under ``constraint`` that the method does not take (its spec's
    schema: nothing reads them). Deprecated keys count at their new place (:data:`~hcrl_torchrl.training.config.DEPRECATED_KEYS`)."""
    old, new = migrate_deprecated_keys(old.copy(), warn=False), migrate_deprecated_keys(new.copy(), warn=False)
    flat_old, flat_new = _flatten(OmegaConf.to_container(old)), _flatten(OmegaConf.to_container(new))
    schema = constraint_method(new.constraint.name).schema
    for key, value in ADDED_KEYS.items():  # a run of an earlier version ran with the behaviour these keys now name
        if key in flat_new:
            flat_old.setdefault(key, value)
    changes = []
    for key in sorted(flat_old):
        if any(key == k or (k.endswith(".") and key.startswith(k)) for k in _RESUMABLE_CHANGES):
            continue
        if key not in flat_new and key.startswith("constraint.") and key.split(".", 1)[1] not in schema:
            continue
        if flat_old.get(key, "<absent>") != flat_new.get(key, "<absent>"):
            changes.append(f"{key}: {flat_old.get(key, '<absent>')!r} -> {flat_new.get(key, '<absent>')!r}")
    return changes


def _scalars(metrics: dict) -> dict:
    """The metrics with each vector entry (one value per cost component: ``lagrange``, ``objective_cost``) as
    ``<key>/<k>`` scalars."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, torch.Tensor) and value.numel() > 1:
            out.update({f"{key}/{k}": v for k, v in enumerate(value.detach().reshape(-1))})
        else:
            out[key] = value
    return out


def _flatten(node, prefix: str = "") -> dict:
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


@torch.no_grad()
def evaluate(policy, env, episodes: int, max_steps: int = 1000, rollouts: list | None = None) -> dict[str, float]:
    """TAR and cost as in the paper: the mean undiscounted episode reward and episode cost of the
    deterministic policy over ``episodes`` episodes of the (single, unbatched) evaluation env. ``rollouts``, a
    list, receives each episode's rollout (for examining what the policy did)."""
    rewards, costs = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            rollout = env.rollout(max_steps, policy, auto_cast_to_device=True)  # stops at the episode's end
            if rollouts is not None:
                rollouts.append(rollout)
            rewards.append(float(rollout["next", "episode_reward"][-1]))
            costs.append(rollout["next", "episode_cost"][-1].reshape(-1).tolist())  # one total per cost component
    costs = np.asarray(costs)
    out = {"TAR": float(np.mean(rewards)), "cost": float(np.mean(costs[:, 0])), "episodes": episodes,
           "TAR_std": float(np.std(rewards)), "cost_std": float(np.std(costs[:, 0]))}
    if costs.shape[1] > 1:  # extra cost components (e.g. ActionEnergyCost): "cost" stays the env's own
        out["costs"] = costs.mean(0).tolist()
    return out


def _numpy_array_globals() -> list:
    """What a checkpoint of an earlier version needs to unpickle its numpy RNG state: numpy arrays, no code."""
    try:
        from numpy._core.multiarray import _reconstruct
    except ImportError:  # numpy < 2
        from numpy.core.multiarray import _reconstruct
    return [_reconstruct, np.ndarray, np.dtype, type(np.dtype(np.uint32))]


def load_checkpoint(path: Path) -> dict:
    """``torch.load(path, weights_only=True)``: tensors and plain containers only, so opening a checkpoint
    cannot run code; a truncated, corrupted or foreign file raises an error naming it."""
    try:
        with torch.serialization.safe_globals(_numpy_array_globals()):
            return torch.load(path, weights_only=True)
    except pickle.UnpicklingError as err:
        reason = [line for line in str(err).splitlines()
                  if "but got" in line or "unsupported GLOBAL" in line or line.startswith("Unsupported")]
        raise ValueError(f"{path} holds objects other than tensors and plain containers; refusing to unpickle "
                         f"it (torch.load weights_only=True): {(reason or [''])[-1].strip()}") from None
    except (RuntimeError, EOFError, OSError) as err:
        raise ValueError(f"{path} is not a readable checkpoint (truncated or corrupted?): "
                         f"{str(err).splitlines()[0]}") from None


def _lock_run_dir(run_dir: Path):
    """An exclusive lock on ``run_dir/run.lock`` (released by the OS when the process ends, however it ends)."""
    handle = open(run_dir / "run.lock", "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        owner = handle.read().strip() or "?"
        handle.close()
        raise RuntimeError(f"{run_dir} is being run by another process (pid {owner}); nothing was written") from None
    handle.seek(0)
    handle.truncate()
    handle.write(str(os.getpid()))
    handle.flush()
    return handle


class Run:
    """A run directory (Hydra's), its logger and progress bar, and its checkpoint.

    ``Run(cfg, algorithm)`` checks the config first. A fresh run refuses a directory that already holds a
    checkpoint or an ``eval.json`` (nothing is overwritten); ``resume=<run dir>`` continues that run with its
    counters, networks, optimizers, multiplier, replay buffer and RNG states.
    """

    def __init__(self, cfg: DictConfig, algorithm: str, run_dir: Path | str | None = None) -> None:
        migrate_deprecated_keys(cfg)
        check_config(cfg, algorithm)
        self.cfg, self.algorithm = cfg, algorithm
        self.device = resolve_device(cfg.device)
        self.resumed = cfg.resume is not None
        if self.resumed:
            self.dir = Path(cfg.resume)
        else:  # Hydra's output dir, unless given (a config composed outside @hydra.main has none)
            self.dir = Path(run_dir) if run_dir is not None else Path(HydraConfig.get().runtime.output_dir)
        self.finished = self._check_dir()
        if self.finished:  # nothing to do: the scripts return at once (exit status 0)
            print(f"{self.dir} already finished its {cfg.total_frames} frames (eval.json); nothing to do")
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = _lock_run_dir(self.dir)  # held until the process ends: one process per run directory
        # a resumed run keeps its original config.yaml; the config it was resumed with is written beside it
        (self.dir / ("config_resumed.yaml" if self.resumed else "config.yaml")).write_text(OmegaConf.to_yaml(cfg))
        self.frames = 0
        self.iterations = 0
        self.next_eval = cfg.eval_every
        self.next_checkpoint = cfg.checkpoint_every
        self.history: list[dict] = []
        self._seed(cfg.seed)
        self.logger = self._make_logger()
        self._start = time.perf_counter()
        self._start_frames = 0  # frames of earlier sessions of a resumed run (set by restore)
        self._earlier_time: float | None = 0.0  # training seconds of earlier sessions (None: not recorded)
        self._bar = None
        self.env = self.eval_env = None  # set by make_envs; their states are part of every checkpoint
        self.collects_in_workers = False
        # the eval env's state as the latest evaluation began: checkpointed, so that its episodes can be replayed
        self._eval_start_state: dict | None = None
        self._rng_to_restore = None  # a resumed run's RNG states, set when its first batch is collected
        # a deadline (stop_at, Unix time) or SIGTERM ends the session at the next batch boundary, after a
        # checkpoint (see stop_requested); the run is then resumable with resume=<run dir>
        self.stop_at = math.inf if cfg.get("stop_at") is None else float(cfg.stop_at)
        self._terminated = False
        signal.signal(signal.SIGTERM, self._on_sigterm)

    def _check_dir(self) -> bool:
        """Refuse a fresh run in a used directory, and a resume without a checkpoint or with another config;
        True when the resumed run has already finished its budget."""
        cfg = self.cfg
        if self.resumed and not has_checkpoint(self.dir):
            raise FileNotFoundError(f"resume={cfg.resume!r}: no checkpoint there ({POINTER} or {CHECKPOINT})")
        if not self.resumed:
            if has_checkpoint(self.dir) or (self.dir / "eval.json").exists():
                raise FileExistsError(f"{self.dir} already holds a run; pass resume={self.dir} or another hydra.run.dir")
            return False
        changes = _config_changes(OmegaConf.load(self.dir / "config.yaml"), cfg)
        if changes:
            raise ValueError(f"resume={cfg.resume!r} with a config that differs from the run's (only total_frames, "
                             f"logging and run control may change): " + "; ".join(changes))
        done = self.dir / "eval.json"
        return done.exists() and json.loads(done.read_text()).get("frames", 0) >= cfg.total_frames

    def _on_sigterm(self, signum, frame) -> None:
        self._terminated = True

    def stop_requested(self) -> bool:
        """True once the session's deadline passed or SIGTERM arrived: save, then return without finishing."""
        return self._terminated or time.time() >= self.stop_at

    # --- setup ------------------------------------------------------------------------------------------
    @staticmethod
    def _seed(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _make_logger(self):
        backend = self.cfg.logger.backend
        if backend == "none":
            return None
        from torchrl.record.loggers import CSVLogger, WandbLogger

        name = f"{self.algorithm}_{self.cfg.constraint.name}_{self.cfg.env.id}_seed{self.cfg.seed}"
        if backend == "csv":
            return CSVLogger(exp_name="logs", log_dir=str(self.dir))
        return WandbLogger(exp_name=name, save_dir=str(self.dir), project=self.cfg.logger.project,
                           offline=self.cfg.logger.mode == "offline", config=OmegaConf.to_container(self.cfg))

    def make_envs(self):
        """(training env, evaluation env), the latter seeded apart from the former."""
        cfg = self.cfg
        # the backend is the config's (native by default), never "whatever happens to import"
        env = make_training_env(cfg, cfg.seed, self.device)  # the transform group's entries, in order
        eval_env = make_env(cfg.env.id, seed=cfg.seed + EVAL_SEED_OFFSET, device=self.device, backend=cfg.env.backend)
        eval_env = eval_transforms(cfg, env, eval_env)  # those that change what the policy sees, frozen
        self.env, self.eval_env = env, eval_env
        # a multi-process collector steps envs of its own (env_factory); this one then gives the specs only
        self.collects_in_workers = collects_in_workers(cfg)
        return env, eval_env

    def env_factory(self):
        """``factory(seed) -> env``: the training env of a collector worker (multi-process collectors)."""
        return worker_env_factory(self.cfg, self.device)

    # --- the loop ---------------------------------------------------------------------------------------
    def iterate(self, collector):
        """Yield the collector's batches, counting frames and showing a progress bar."""
        self._bar = tqdm(total=self.cfg.total_frames, initial=self.frames, desc=f"{self.algorithm}-{self.cfg.constraint.name}",
                         disable=not self.cfg.progress_bar, dynamic_ncols=True)
        if self._rng_to_restore is not None:  # after everything built before the loop drew what it draws
            set_global_rng_state(self._rng_to_restore)
            self._rng_to_restore = None
        for data in collector:
            if self.frames >= self.cfg.total_frames:
                break
            self.frames += data.numel()
            self.iterations += 1
            self._bar.update(data.numel())
            yield data
            if self.frames >= self.cfg.total_frames:
                break
        self._bar.close()

    def log(self, metrics: dict[str, float], data: TensorDictBase | None = None) -> None:
        """Log scalars at the current frame count (with train TAR / cost of episodes finished in ``data``)."""
        metrics = _scalars(metrics)
        if data is not None:
            done = data["next", "done"].squeeze(-1)
            if bool(done.any()):
                metrics["train/TAR"] = float(data["next", "episode_reward"].squeeze(-1)[done].mean())
                cost = finished_episode_cost(data).reshape(-1)  # one mean per cost component
                metrics["train/cost"] = float(cost[0])  # the env's own cost (the only one, but for extra components)
                if cost.numel() > 1:
                    metrics.update({f"train/cost/{k}": float(c) for k, c in enumerate(cost)})
        metrics["frames_per_s"] = (self.frames - self._start_frames) / max(time.perf_counter() - self._start, 1e-9)
        if self.logger is not None:
            for key, value in metrics.items():
                self.logger.log_scalar(key, float(value), step=self.frames)
        if self._bar is not None:
            shown = {k.split("/")[-1]: f"{v:.3g}" for k, v in metrics.items()
                     if k in ("train/TAR", "train/cost", "lagrange")}
            self._bar.set_postfix(shown, refresh=False)

    def due(self, what: str) -> bool:
        attr = f"next_{what}"
        if self.frames >= getattr(self, attr):
            every = self.cfg.eval_every if what == "eval" else self.cfg.checkpoint_every
            setattr(self, attr, (self.frames // every + 1) * every)
            return True
        return False

    def evaluate(self, policy, env) -> dict:
        sync_eval_transforms(self.env, env)  # e.g. VecNormV2: the training env's statistics, frozen
        if hasattr(env, "world_state"):
            self._eval_start_state = env.world_state()
        result = {**evaluate(policy, env, self.cfg.eval_episodes), "frames": self.frames}
        self.history.append(result)
        self.log({"eval/TAR": result["TAR"], "eval/cost": result["cost"]})
        return result

    def finish(self, policy, env) -> dict:
        """Final evaluation (reusing a periodic one made at the same frame count), written to ``eval.json``."""
        if self.history and self.history[-1]["frames"] == self.frames:
            result = self.history[-1]
        else:
            result = self.evaluate(policy, env)
        out = {**result, "algorithm": self.algorithm, "constraint": self.cfg.constraint.name,
               "env": self.cfg.env.id, "num_envs": self.cfg.env.get("num_envs", 1), "seed": self.cfg.seed,
               "rho0": self.cfg.rho0, "cost_limit": OmegaConf.to_object(self.cfg.cost_limit)
               if isinstance(self.cfg.cost_limit, ListConfig) else self.cfg.cost_limit, "history": self.history,
               "wall_time_s": time.perf_counter() - self._start, "train_time_s": self.train_time_s}
        # whole or not at all: a finished run is recognised by its eval.json (the campaign never reruns it)
        _replace_whole(self.dir / "eval.json", json.dumps(out, indent=2).encode())
        return out

    @property
    def train_time_s(self) -> float | None:
        """Wall seconds of every session of the run so far (None when an earlier session did not record its
        own: a checkpoint of an earlier version)."""
        if self._earlier_time is None:
            return None
        return self._earlier_time + time.perf_counter() - self._start

    # --- checkpoints ------------------------------------------------------------------------------------
    def save(self, agent) -> None:
        """Checkpoint the agent (with its replay buffer, if it has one), the counters, RNGs and envs."""
        buffer = getattr(agent, "replay_buffer", None)
        state = {"agent": agent.state_dict(), "frames": self.frames, "iterations": self.iterations,
                 "next_eval": self.next_eval, "next_checkpoint": self.next_checkpoint, "history": self.history,
                 "rng": global_rng_state(), "envs": self._env_states(), "train_time_s": self.train_time_s}
        # the whole checkpoint (state and replay buffer) goes to a new directory; a rename makes it complete,
        # the pointer's atomic replacement makes it current, and only then are the older ones deleted: a kill at
        # any moment leaves the previous checkpoint or the new one, whole
        units = self.dir / CHECKPOINTS
        units.mkdir(exist_ok=True)
        for stale in units.glob(".tmp-*"):  # a save interrupted earlier
            shutil.rmtree(stale)
        name = f"{self.frames:012d}-{time.time_ns()}"
        tmp = units / f".tmp-{name}"
        tmp.mkdir()
        buffer_bytes = io.BytesIO()
        torch.save(state, buffer_bytes)
        _write_synced(tmp / "state.pt", buffer_bytes.getvalue())
        if buffer is not None:
            buffer.dumps(tmp / "replay_buffer")
        os.replace(tmp, units / name)
        _replace_whole(self.dir / POINTER, json.dumps({"latest": f"{CHECKPOINTS}/{name}"}).encode())
        for old in units.iterdir():
            if old.name != name:
                shutil.rmtree(old)
        for legacy in (self.dir / CHECKPOINT, self.dir / "replay_buffer"):  # an earlier version's checkpoint
            if legacy.is_dir():
                shutil.rmtree(legacy)
            elif legacy.exists():
                legacy.unlink()
        progress = {"frames": self.frames, "total_frames": self.cfg.total_frames, "history": self.history,
                    "train_time_s": state["train_time_s"]}
        _replace_whole(self.dir / PROGRESS, json.dumps(progress).encode())

    def restore(self, agent) -> None:
        """Load the checkpoint of a resumed run into the agent (and its replay buffer) and the envs (no-op for
        a fresh run)."""
        if not self.resumed:
            return
        state_file, buffer_dir = latest_checkpoint(self.dir)
        state = load_checkpoint(state_file)
        agent.load_state_dict(state["agent"])
        self.frames, self.iterations = state["frames"], state["iterations"]
        self._start_frames = self.frames
        self._earlier_time = state.get("train_time_s")
        self.next_eval, self.next_checkpoint = state["next_eval"], state["next_checkpoint"]
        self.history = state["history"]
        self._rng_to_restore = state["rng"]
        self._load_env_states(state.get("envs"))
        buffer = getattr(agent, "replay_buffer", None)
        if buffer is not None and buffer_dir.exists():
            buffer.loads(buffer_dir)

    def _env_states(self) -> dict:
        """The training and evaluation envs' states, where they can be snapshot (the native envs)."""
        envs = (("eval", self.eval_env),) if self.collects_in_workers else (("train", self.env), ("eval", self.eval_env))
        states = {name: env.world_state() for name, env in envs if hasattr(env, "world_state")}
        if self._eval_start_state is not None:
            states[EVAL_START_STATE] = self._eval_start_state
        if isinstance(self.env, TransformedEnv):  # the transforms' statistics (VecNormV2), whatever the collector
            states["train_transform"] = self.env.transform.state_dict()
        return states

    def _load_env_states(self, states: dict | None) -> None:
        """Continue the envs' episodes and RNG streams; without a saved state (the original Safety-Gymnasium
        backend, or a checkpoint of an earlier version) the envs start afresh from their seeds and the episode
        the run was in restarts."""
        states = states or {}
        self._eval_start_state = states.get(EVAL_START_STATE)
        if "train_transform" in states and isinstance(self.env, TransformedEnv):
            self.env.transform.load_state_dict(states["train_transform"])
        for name, env in (("train", self.env), ("eval", self.eval_env)):
            if name == "train" and self.collects_in_workers:
                print(f"{self.dir}: collector={self.cfg.collector._target_.rsplit('.', 1)[-1]}: the workers' "
                      f"episodes start afresh from their seeds")
                continue
            if name in states and hasattr(env, "load_world_state"):
                env.load_world_state(states[name])
            elif env is not None:
                print(f"{self.dir}: the {name} env's state was not saved; its episodes start afresh from its seed")

    @property
    def frames_left(self) -> int:
        return max(self.cfg.total_frames - self.frames, 0)
