"""Experiment campaigns: a grid of training runs, advanced a few hours at a time, resumable, never repeated.

A campaign (``conf/campaign/<name>.yaml``) lists grids of (algorithm, env, constraint, seed, rho0, budget).
:func:`run_campaign` starts or resumes every unfinished run of it, ``jobs`` processes at a time with
``threads`` torch threads each, each with ``stop_at`` set to the session's deadline, so that every process
checkpoints and exits at its first batch after the deadline (resumable); finished runs (an ``eval.json``)
are never run again, and a run held by a live process (its ``run.lock``) is never started twice. Each run
lives in ``<root>/<campaign>/<env id>/<run name>``; its small files (``progress.json`` with the evaluation
history, ``eval.json``, ``config.yaml``) are copied to ``<results>/<campaign>/...`` for committing.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from .config import CONSTRAINTS, ON_POLICY_ONLY
from .run import has_checkpoint

__all__ = ["CampaignError", "Job", "build_jobs", "run_campaign", "slurm_commands", "status_table"]

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = {"dsac": "dsac_hlag.py", "ppo": "ppo_hlag.py"}
LOCK = "run.lock"
_GRID_KEYS = {"algorithm", "envs", "constraints", "seeds", "rho0", "total_frames", "overrides"}


class CampaignError(ValueError):
    """A campaign that cannot run as declared (raised before anything starts)."""


@dataclass
class Job:
    """One run of the grid."""

    algorithm: str
    env: str  # the env config name (conf/env/<env>.yaml)
    env_id: str
    constraint: str
    seed: int
    rho0: float
    total_frames: int
    overrides: list[str] = field(default_factory=list)
    run_dir: Path = Path()

    @property
    def name(self) -> str:
        rho = f"_rho{self.rho0:g}" if self.constraint == "hlag" else ""
        return f"{self.algorithm}_{self.constraint}{rho}_seed{self.seed}"

    def command(self, *, stop_at: float | None, resume: bool) -> list[str]:
        args = [sys.executable, str(ROOT / "sota-implementations" / SCRIPTS[self.algorithm]),
                f"env={self.env}", f"constraint={self.constraint}", f"seed={self.seed}", f"rho0={self.rho0}",
                f"total_frames={self.total_frames}", f"hydra.run.dir={self.run_dir}", "progress_bar=false",
                *self.overrides]
        if stop_at is not None:
            args.append(f"stop_at={stop_at:.0f}")
        if resume:
            args.append(f"resume={self.run_dir}")
        return args


def _env_ids(conf_dir: Path) -> dict[str, str]:
    return {p.stem: OmegaConf.load(p).id for p in sorted((conf_dir / "env").glob("*.yaml"))}


def _as_list(value, name: str, grid: int) -> list:
    if isinstance(value, (list, ListConfig)):
        if not value:
            raise CampaignError(f"grids[{grid}].{name} is empty")
        return list(value)
    return [value]


def build_jobs(campaign: DictConfig, root: Path, conf_dir: Path = ROOT / "conf") -> list[Job]:
    """Every run of the campaign's grids, checked: unknown envs, constraints, algorithms, bad seeds, rho0 or
    budgets raise :class:`CampaignError` naming the grid, the key and the value."""
    env_ids = _env_ids(conf_dir)
    if not campaign.get("name") or not str(campaign.name).replace("_", "").replace("-", "").isalnum():
        raise CampaignError(f"campaign.name must be a plain name (letters, digits, _ and -), got {campaign.get('name')!r}")
    grids = campaign.get("grids")
    if not grids:
        raise CampaignError(f"campaign {campaign.name!r} declares no grids")
    jobs, seen = [], set()
    for i, grid in enumerate(grids):
        unknown = set(grid) - _GRID_KEYS
        if unknown:
            raise CampaignError(f"grids[{i}] has unknown keys {sorted(unknown)}; accepted: {sorted(_GRID_KEYS)}")
        algorithm = grid.get("algorithm")
        if algorithm not in SCRIPTS:
            raise CampaignError(f"grids[{i}].algorithm must be one of {sorted(SCRIPTS)}, got {algorithm!r}")
        total = grid.get("total_frames")
        if isinstance(total, bool) or not isinstance(total, int) or total <= 0:
            raise CampaignError(f"grids[{i}].total_frames must be a positive integer, got {total!r}")
        overrides = [str(o) for o in grid.get("overrides", [])]
        for env in _as_list(grid.get("envs"), "envs", i):
            if env not in env_ids:
                raise CampaignError(f"grids[{i}]: unknown env {env!r}; env configs: {', '.join(env_ids)}")
            for constraint in _as_list(grid.get("constraints"), "constraints", i):
                if constraint not in CONSTRAINTS:
                    raise CampaignError(f"grids[{i}]: unknown constraint {constraint!r}; one of {CONSTRAINTS}")
                if algorithm == "dsac" and constraint in ON_POLICY_ONLY:
                    raise CampaignError(f"grids[{i}]: constraint {constraint!r} is on-policy only (algorithm: ppo)")
                rhos = _as_list(grid.get("rho0", 0.9), "rho0", i) if constraint == "hlag" else [0.9]
                for rho0 in rhos:
                    if isinstance(rho0, bool) or not isinstance(rho0, (int, float)) or not 0 <= rho0 < 1:
                        raise CampaignError(f"grids[{i}].rho0 values must be numbers in [0, 1), got {rho0!r}")
                    for seed in _as_list(grid.get("seeds"), "seeds", i):
                        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                            raise CampaignError(f"grids[{i}].seeds must be integers >= 0, got {seed!r}")
                        job = Job(algorithm, env, env_ids[env], constraint, seed, float(rho0), total, overrides)
                        job.run_dir = Path(root) / str(campaign.name) / job.env_id / job.name
                        if job.run_dir in seen:
                            continue  # the same run declared by two grids (e.g. rho0=0.9 in both)
                        seen.add(job.run_dir)
                        jobs.append(job)
    return jobs


def _held(run_dir: Path) -> bool:
    """Whether a live process holds the run's lock (the training script holds it while it runs)."""
    path = run_dir / LOCK
    if not path.exists():
        return False
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


def job_state(job: Job) -> tuple[str, int]:
    """(state, frames reached): done, running (held by a live process), partial or pending."""
    if (job.run_dir / "eval.json").exists():
        return "done", int(json.loads((job.run_dir / "eval.json").read_text()).get("frames", job.total_frames))
    if _held(job.run_dir):
        state = "running"
    else:
        state = "partial" if has_checkpoint(job.run_dir) else "pending"
    progress = job.run_dir / "progress.json"
    frames = int(json.loads(progress.read_text())["frames"]) if progress.exists() else 0
    return state, frames


def status_table(jobs: list[Job]) -> str:
    """One line per run (state, frames reached / budget) and a count per state."""
    rows, counts = [], {}
    for job in jobs:
        state, frames = job_state(job)
        counts[state] = counts.get(state, 0) + 1
        rows.append(f"| {job.env_id} | {job.name} | {state} | {frames:,} / {job.total_frames:,} |")
    summary = ", ".join(f"{counts[s]} {s}" for s in ("done", "running", "partial", "pending") if s in counts)
    return "\n".join(["| task | run | state | frames |", "|---|---|---|---|", *rows, "", summary])


def sync_results(jobs: list[Job], root: Path, results: Path) -> int:
    """Copy each run's small files (progress.json, eval.json, config.yaml) under ``results``; returns the count."""
    copied = 0
    for job in jobs:
        for name in ("progress.json", "eval.json", "config.yaml"):
            src = job.run_dir / name
            if src.exists():
                dst = Path(results) / job.run_dir.relative_to(root) / name
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
                copied += 1
    return copied


def _order(jobs: list[Job]) -> list[Job]:
    """Partial runs first (finish what was started), then by seed, so every method gets its seed 0 first."""
    states = {id(j): job_state(j)[0] for j in jobs}
    todo = [j for j in jobs if states[id(j)] in ("partial", "pending")]
    return sorted(todo, key=lambda j: (states[id(j)] != "partial", j.seed))


def run_campaign(cfg: DictConfig, *, log=print) -> dict:
    """Advance the campaign ``cfg.campaign`` for at most ``cfg.hours`` (see the module docstring)."""
    hours = cfg.get("hours")
    if isinstance(hours, bool) or not isinstance(hours, (int, float)) or not hours > 0:
        raise CampaignError(f"hours must be a number > 0, got {hours!r}")
    for key in ("jobs", "threads"):
        value = cfg.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise CampaignError(f"{key} must be an integer >= 1, got {value!r}")
    root, results = Path(cfg.root).absolute(), Path(cfg.results).absolute()
    jobs = build_jobs(cfg.campaign, root)
    deadline = time.time() + float(cfg.hours) * 3600
    log(f"campaign {cfg.campaign.name}: {len(jobs)} runs, {cfg.jobs} at a time, until "
        f"{time.strftime('%H:%M:%S', time.localtime(deadline))}\n" + status_table(jobs))
    queue = _order(jobs)
    running: dict[int, tuple[Job, subprocess.Popen]] = {}
    failed: list[str] = []
    env = {**os.environ, "OMP_NUM_THREADS": str(cfg.threads), "MKL_NUM_THREADS": str(cfg.threads)}
    stopping = False

    def stop(signum, frame):  # forward a stop to the runs: each checkpoints and exits
        nonlocal stopping
        stopping = True
        for _, proc in running.values():
            proc.send_signal(signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, stop), signal.signal(signal.SIGINT, stop)
    try:
        while queue or running:
            while (queue and len(running) < cfg.jobs and not stopping
                   and time.time() < deadline - float(cfg.min_start_s)):
                job = queue.pop(0)
                if job_state(job)[0] not in ("partial", "pending"):
                    continue  # finished or taken by another process since the queue was made
                job.run_dir.mkdir(parents=True, exist_ok=True)
                resume = has_checkpoint(job.run_dir)
                out = open(job.run_dir / "train.log", "a")
                proc = subprocess.Popen(job.command(stop_at=deadline, resume=resume), stdout=out,
                                        stderr=subprocess.STDOUT, cwd=ROOT, env=env)
                out.close()
                running[proc.pid] = (job, proc)
                log(f"{'resumed' if resume else 'started'} {job.env_id}/{job.name} (pid {proc.pid})")
            if not running and (stopping or time.time() >= deadline - float(cfg.min_start_s)):
                break
            time.sleep(float(cfg.poll_s))
            for pid, (job, proc) in list(running.items()):
                if proc.poll() is None:
                    if time.time() > deadline + float(cfg.grace_s):  # past the deadline and its grace: stop it
                        proc.send_signal(signal.SIGTERM)
                    continue
                del running[pid]
                state, frames = job_state(job)
                if proc.returncode != 0:
                    failed.append(f"{job.env_id}/{job.name} (exit {proc.returncode}, log {job.run_dir / 'train.log'})")
                log(f"{job.env_id}/{job.name}: {state} at {frames:,} frames (exit {proc.returncode})")
                sync_results([job], root, results)
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
    sync_results(jobs, root, results)
    table = status_table(jobs)
    log(table + ("\nfailed: " + "; ".join(failed) if failed else ""))
    states = [job_state(j)[0] for j in jobs]
    return {"runs": len(jobs), "done": states.count("done"), "partial": states.count("partial"),
            "pending": states.count("pending"), "running": states.count("running"), "failed": failed}


def slurm_commands(cfg: DictConfig) -> list[list[str]]:
    """One Hydra multirun per (grid, env, constraint, rho0) through the submitit Slurm launcher, writing the
    same run directories as the local runner (so either can resume the other's runs)."""
    jobs = build_jobs(cfg.campaign, Path(cfg.root).absolute())
    seeds: dict[tuple, list[int]] = {}
    first: dict[tuple, Job] = {}
    for job in jobs:
        key = (job.algorithm, job.env, job.constraint, job.rho0, job.total_frames, tuple(job.overrides))
        seeds.setdefault(key, []).append(job.seed)
        first.setdefault(key, job)
    commands = []
    for key, job in first.items():
        rho = f"_rho{job.rho0:g}" if job.constraint == "hlag" else ""
        commands.append([
            sys.executable, str(ROOT / "sota-implementations" / SCRIPTS[job.algorithm]), "-m",
            "hydra/launcher=submitit_slurm", f"env={job.env}", f"constraint={job.constraint}", f"rho0={job.rho0}",
            f"seed={','.join(map(str, sorted(seeds[key])))}", f"total_frames={job.total_frames}",
            "progress_bar=false", f"hydra.sweep.dir={job.run_dir.parent}",
            f"hydra.sweep.subdir={job.algorithm}_{job.constraint}{rho}_seed${{seed}}", *job.overrides,
        ])
    return commands
