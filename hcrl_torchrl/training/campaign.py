"""Experiment campaigns: a grid of training runs, advanced a few hours at a time, resumable, never repeated.

A campaign (``conf/campaign/<name>.yaml``) lists grids of (algorithm, env, constraint, seed, rho0, budget);
a grid may also set ``schedule_frames`` (the lr schedules' horizon, passed to the run), ``num_envs``,
``overrides`` and ``variants`` (``{name: [overrides]}``: one run per variant, named ``..._<name>``, e.g.
``fpu1: [frames_per_update=1]``). ``algorithm: random`` is a random-policy grid: one evaluation per (task,
seed) by ``hcrl_torchrl.cli.random_baseline`` under the trained runs' evaluation protocol. The runner
takes the runs grid by grid in the file's order, each grid by seed (partial runs first), so a campaign's
order, and what a stop leaves, is how it lists its grids.
:func:`run_campaign` starts or resumes every unfinished run of it, ``jobs`` processes at a time with
``threads`` torch threads each, each with ``stop_at`` set to the session's deadline, so that every process
checkpoints and exits at its first batch after the deadline (resumable); finished runs (an ``eval.json``)
are never run again, and a run held by a live process (its ``run.lock``) is never started twice. Each run
lives in ``<root>/<campaign>/<env id>/<run name>``; its small files (``progress.json`` with the evaluation
history, ``eval.json``, ``config.yaml``) are copied to ``<results>/<campaign>/...`` for committing. A run whose
committed copy holds an ``eval.json`` at the run's budget counts as done even where ``<root>`` is gone (a fresh
checkout): the large files are not committed, the result is. Since those large files are lost with a
checkout, a session starts a run only when it can expect to finish it before the deadline: the expectation is
the run's frames left times the seconds per frame recorded (``train_time_s`` in ``progress.json``) by the
campaign's runs of the same method and task, here or committed, times ``fit_margin``; a run with nothing to
estimate from is started.
"""

from __future__ import annotations

import fcntl
import fnmatch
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

from ..constraints import constraint_method
from ..validation import check_number
from .logs import SCALARS, scalar_file
from .mechanism import STATS
from .run import has_checkpoint

__all__ = ["CampaignError", "Job", "build_jobs", "expected_seconds", "remaining_seconds", "run_campaign", "select_jobs",
           "slurm_commands", "status_table"]

CONF = Path(__file__).resolve().parents[1] / "conf"  # the package's configs (the repository's conf/)
SCRIPTS = {"dsac": "dsac_hlag", "ppo": "ppo_hlag", "random": "random_baseline"}  # modules of hcrl_torchrl.cli


def script_command(algorithm: str) -> list[str]:
    """The command that runs ``algorithm``'s script: the installed package's module (a wheel or a checkout)."""
    return [sys.executable, "-m", f"hcrl_torchrl.cli.{SCRIPTS[algorithm]}"]
RANDOM = "random"  # the uniform-random policy: evaluated once per (task, seed), nothing trained
LOCK = "run.lock"
_GRID_KEYS = {"algorithm", "envs", "constraints", "seeds", "rho0", "total_frames", "schedule_frames", "num_envs",
              "overrides", "variants"}
_RANDOM_KEYS = {"algorithm", "envs", "constraints", "seeds", "overrides"}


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
    num_envs: int = 1  # env.num_envs: worlds collected in one batched env
    results_dir: Path | None = None  # where the run's small files are copied (committed)
    schedule_frames: int | None = None  # the lr schedules' horizon (None: the script's default, total_frames)
    variant: str = ""  # the name of the grid's variant (its overrides are in ``overrides``), part of the run name
    grid: int = 0  # the index of the grid that declared the run (the runner's order follows the file)

    @property
    def name(self) -> str:
        return f"{self.stem}_seed{self.seed}"

    @property
    def stem(self) -> str:
        """The run name without its seed: ``<algorithm>_<constraint>``, then ``_rho<rho0>`` for the methods with
        a trust region (the harmonic ones), ``_x<num_envs>`` for batched collection and ``_<variant>`` for a
        grid's named variant; ``random`` for the random policy."""
        if self.algorithm == RANDOM:
            return RANDOM
        rho = f"_rho{self.rho0:g}" if constraint_method(self.constraint).uses_rho0 else ""
        envs = f"_x{self.num_envs}" if self.num_envs > 1 else ""
        variant = f"_{self.variant}" if self.variant else ""
        return f"{self.algorithm}_{self.constraint}{rho}{envs}{variant}"

    @property
    def settings(self) -> tuple:
        """What the run is, beyond its directory (two grids declaring one run must agree on it)."""
        return (self.algorithm, self.env, self.constraint, self.seed, self.rho0, self.total_frames,
                self.schedule_frames, self.num_envs, tuple(self.overrides))

    @property
    def run_overrides(self) -> list[str]:
        """The grid's overrides, after ``env.num_envs`` when the run collects from a batch of envs."""
        return [*([f"env.num_envs={self.num_envs}"] if self.num_envs > 1 else []), *self.overrides]

    def command(self, *, stop_at: float | None, resume: bool) -> list[str]:
        args = [*script_command(self.algorithm),
                f"env={self.env}", f"constraint={self.constraint}", f"seed={self.seed}", f"rho0={self.rho0}",
                *([] if self.algorithm == RANDOM else [f"total_frames={self.total_frames}"]),
                *([] if self.schedule_frames is None else [f"schedule_frames={self.schedule_frames}"]),
                f"hydra.run.dir={self.run_dir}", "progress_bar=false", *self.run_overrides]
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


def build_jobs(campaign: DictConfig, root: Path, conf_dir: Path = CONF,
               results: Path | None = None) -> list[Job]:
    """Every run of the campaign's grids, checked: unknown envs, constraints, algorithms, bad seeds, rho0 or
    budgets raise :class:`CampaignError` naming the grid, the key and the value. ``results``: the directory
    the runs' small files are copied to (its finished runs count as done)."""
    env_ids = _env_ids(conf_dir)
    if not campaign.get("name") or not str(campaign.name).replace("_", "").replace("-", "").isalnum():
        raise CampaignError(f"campaign.name must be a plain name (letters, digits, _ and -), got {campaign.get('name')!r}")
    grids = campaign.get("grids")
    if not grids:
        raise CampaignError(f"campaign {campaign.name!r} declares no grids")
    jobs, seen = [], {}
    for i, grid in enumerate(grids):
        for job in _grid_jobs(grid, i, env_ids):
            job.run_dir = Path(root) / str(campaign.name) / job.env_id / job.name
            if results is not None:
                job.results_dir = Path(results) / str(campaign.name) / job.env_id / job.name
            if job.run_dir not in seen:  # the same run may be declared by two grids (e.g. rho0=0.9 in both)
                seen[job.run_dir] = job
                jobs.append(job)
            elif seen[job.run_dir].settings != job.settings:  # ... but not as two different runs
                raise CampaignError(f"grids[{seen[job.run_dir].grid}] and grids[{i}] both declare {job.env_id}/"
                                    f"{job.name} with other settings ({seen[job.run_dir].settings} against "
                                    f"{job.settings}); give one of them a variant (variants: {{<name>: [overrides]}})")
    return jobs


def _positive_int(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and value > 0


def _variants(grid, i: int) -> list[tuple[str, list[str]]]:
    """The grid's variants, ``{name: [overrides]}`` (one run per variant, named ``..._<name>``), in file order;
    none declared: one unnamed variant."""
    variants = grid.get("variants")
    if variants is None:
        return [("", [])]
    if not isinstance(variants, (dict, DictConfig)) or not variants:
        raise CampaignError(f"grids[{i}].variants must be a non-empty mapping {{name: [overrides]}}, got {variants!r}")
    out = []
    for name, extra in variants.items():
        if not str(name).replace("_", "").replace(".", "").isalnum():
            raise CampaignError(f"grids[{i}].variants: a variant name must be letters, digits, _ and ., got {name!r}")
        if not isinstance(extra, (list, ListConfig)) or not extra:
            raise CampaignError(f"grids[{i}].variants.{name} must be a non-empty list of overrides, got {extra!r}")
        out.append((str(name), [str(o) for o in extra]))
    return out


def _random_jobs(grid, i: int, env_ids: dict[str, str]) -> list[Job]:
    """A random-policy grid: one evaluation per (task, seed) by hcrl_torchrl.cli.random_baseline, with
    the trained runs' evaluation protocol (Run.evaluate on the eval env of that seed); nothing to train, so no
    budget, rho0, variants or batched envs."""
    unknown = set(grid) - _RANDOM_KEYS
    if unknown:
        raise CampaignError(f"grids[{i}]: a random-policy grid takes only {sorted(_RANDOM_KEYS)}, not {sorted(unknown)}")
    if list(_as_list(grid.get("constraints", "none"), "constraints", i)) != ["none"]:
        raise CampaignError(f"grids[{i}]: a random-policy grid has no constraint handling (constraints: [none])")
    seeds = _seeds(grid, i)
    overrides = [str(o) for o in grid.get("overrides", [])]
    jobs = []
    for env in _envs(grid, i, env_ids):
        jobs += [Job(RANDOM, env, env_ids[env], "none", seed, 0.9, 0, overrides, grid=i) for seed in seeds]
    return jobs


def _seeds(grid, i: int) -> list:
    seeds = _as_list(grid.get("seeds"), "seeds", i)
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise CampaignError(f"grids[{i}].seeds must be integers >= 0, got {list(seeds)!r}")
    return seeds


def _envs(grid, i: int, env_ids: dict[str, str]) -> list:
    envs = _as_list(grid.get("envs"), "envs", i)
    for env in envs:
        if env not in env_ids:
            raise CampaignError(f"grids[{i}]: unknown env {env!r}; env configs: {', '.join(env_ids)}")
    return envs


def _grid_jobs(grid, i: int, env_ids: dict[str, str]) -> list[Job]:
    unknown = set(grid) - _GRID_KEYS
    if unknown:
        raise CampaignError(f"grids[{i}] has unknown keys {sorted(unknown)}; accepted: {sorted(_GRID_KEYS)}")
    algorithm = grid.get("algorithm")
    if algorithm not in SCRIPTS:
        raise CampaignError(f"grids[{i}].algorithm must be one of {sorted(SCRIPTS)}, got {algorithm!r}")
    if algorithm == RANDOM:
        return _random_jobs(grid, i, env_ids)
    total = grid.get("total_frames")
    if not _positive_int(total):
        raise CampaignError(f"grids[{i}].total_frames must be a positive integer, got {total!r}")
    horizon = grid.get("schedule_frames")
    if horizon is not None and not _positive_int(horizon):
        raise CampaignError(f"grids[{i}].schedule_frames must be a positive integer (or absent: total_frames), "
                            f"got {horizon!r}")
    variants = _variants(grid, i)
    overrides = [str(o) for o in grid.get("overrides", [])]
    num_envs = _as_list(grid.get("num_envs", 1), "num_envs", i)
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in num_envs):
        raise CampaignError(f"grids[{i}].num_envs values must be integers >= 1, got {list(num_envs)!r}")
    seeds = _seeds(grid, i)
    jobs = []
    for env in _envs(grid, i, env_ids):
        for constraint in _as_list(grid.get("constraints"), "constraints", i):
            try:
                spec = constraint_method(constraint)
            except ValueError as err:
                raise CampaignError(f"grids[{i}]: {err}") from None
            if algorithm not in spec.algorithms:
                raise CampaignError(f"grids[{i}]: constraint {constraint!r} applies to {' and '.join(spec.algorithms)} "
                                    f"only, not to {algorithm}")
            rhos = _as_list(grid.get("rho0", 0.9), "rho0", i) if spec.uses_rho0 else [0.9]
            if any(isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 <= r < 1 for r in rhos):
                raise CampaignError(f"grids[{i}].rho0 values must be numbers in [0, 1), got {list(rhos)!r}")
            jobs += [Job(algorithm, env, env_ids[env], constraint, seed, float(rho0), total, [*overrides, *extra],
                         num_envs=n, schedule_frames=horizon, variant=variant, grid=i)
                     for n in num_envs for rho0 in rhos for variant, extra in variants for seed in seeds]
    return jobs


def select_jobs(jobs: list[Job], only) -> list[Job]:
    """The runs that ``only`` selects: shell-style patterns (``fnmatch``) matched against each run's name
    (``ppo_lag_seed2``) and its ``<env id>/<name>``; an empty ``only`` selects every run. A pattern that selects
    no run is refused (a typo would otherwise start nothing without a word)."""
    patterns = [] if only is None else [only] if isinstance(only, str) else [str(p) for p in only]
    if not patterns:
        return list(jobs)
    matched = {p: {id(j) for j in jobs
                   if fnmatch.fnmatchcase(j.name, p) or fnmatch.fnmatchcase(f"{j.env_id}/{j.name}", p)}
               for p in patterns}
    unmatched = [p for p, ids in matched.items() if not ids]
    if unmatched:
        raise CampaignError(f"only: {unmatched!r} select no run of the campaign (run names look like "
                            f"{jobs[0].name!r}, or {jobs[0].env_id + '/' + jobs[0].name!r})")
    chosen = set().union(*matched.values())
    return [j for j in jobs if id(j) in chosen]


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


def _committed_frames(job: Job) -> int | None:
    """The frames of the run's committed ``eval.json`` when it reached the run's budget, else None."""
    if job.results_dir is None or not (job.results_dir / "eval.json").exists():
        return None
    frames = int(json.loads((job.results_dir / "eval.json").read_text()).get("frames", -1))
    return frames if frames == job.total_frames else None


def job_state(job: Job) -> tuple[str, int]:
    """(state, frames reached): done (here or in the committed results), running (held by a live process),
    partial or pending."""
    if (job.run_dir / "eval.json").exists():
        return "done", int(json.loads((job.run_dir / "eval.json").read_text()).get("frames", job.total_frames))
    committed = _committed_frames(job)
    if committed is not None and not job.run_dir.exists():
        return "done", committed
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


# each run's small files, copied to the committed results: its progress, evaluation and config, the logged
# multiplier, training episodes' cost and return (per batch) and harmonic statistics (what
# hcrl_torchrl.training.mechanism and the report read; ~100 lines each)
SMALL_FILES = ("progress.json", "eval.json", "config.yaml", str(scalar_file("lagrange")),
               str(scalar_file("train/cost")), str(scalar_file("train/TAR")),
               *(str(scalar_file(f"harmonic/{k}")) for k in STATS))


# with several cost components the multiplier, the training cost and the harmonic step's vector statistics are
# logged per component (<name>/<k>.csv)
PER_COMPONENT = (scalar_file("lagrange").with_suffix(""), scalar_file("train/cost").with_suffix(""))


def sync_results(jobs: list[Job], root: Path, results: Path) -> int:
    """Copy each run's :data:`SMALL_FILES` (and :data:`PER_COMPONENT` scalars) under ``results``; returns the
    count."""
    copied = 0
    for job in jobs:
        components = [str(p.relative_to(job.run_dir)) for d in PER_COMPONENT if (job.run_dir / d).is_dir()
                      for p in sorted((job.run_dir / d).glob("*.csv"))]
        harmonic = job.run_dir / SCALARS / "harmonic"  # K costs: harmonic/<stat>/<k>.csv
        components += [str(p.relative_to(job.run_dir)) for p in sorted(harmonic.glob("*/*.csv"))]
        for name in (*SMALL_FILES, *components):
            src = job.run_dir / name
            if src.exists():
                dst = Path(results) / job.run_dir.relative_to(root) / name
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
                copied += 1
    return copied


def _recorded_rate(job: Job) -> float | None:
    """Seconds per frame recorded by the run (its progress.json here, else its committed copy)."""
    for directory in (job.run_dir, job.results_dir):
        if directory is not None and (directory / "progress.json").exists():
            progress = json.loads((directory / "progress.json").read_text())
            seconds, frames = progress.get("train_time_s"), progress.get("frames", 0)
            return seconds / frames if seconds is not None and frames > 0 else None
    return None


def expected_seconds(job: Job, jobs: list[Job], rates: dict[Path, float | None] | None = None) -> float | None:
    """The wall seconds the run's frames left are expected to take: the median seconds per frame of the
    campaign's runs of the same method (run name without seed) on the same task, else of the same algorithm,
    env count and overrides on the task (a variant that changes the updates per frame has a rate of its own);
    None when no run of either has recorded its time. ``rates``: each run's
    recorded rate by run directory, when the caller has read them already (one read per run and decision)."""
    rates = {j.run_dir: _recorded_rate(j) for j in jobs} if rates is None else rates
    frames_left = job.total_frames - job_state(job)[1]
    for same in (lambda j: j.stem == job.stem,
                 lambda j: (j.algorithm, j.num_envs, j.overrides) == (job.algorithm, job.num_envs, job.overrides)):
        found = sorted(rates[j.run_dir] for j in jobs
                       if j.env_id == job.env_id and same(j) and rates[j.run_dir] is not None)
        if found:
            return found[len(found) // 2] * frames_left
    return None


def remaining_seconds(jobs: list[Job]) -> tuple[float, list[Job]]:
    """The wall seconds of one job that the unfinished runs are expected to take (:func:`expected_seconds`),
    and the unfinished runs with nothing to estimate from (not counted)."""
    rates = {j.run_dir: _recorded_rate(j) for j in jobs}
    total, unknown = 0.0, []
    for job in jobs:
        if job_state(job)[0] == "done":
            continue
        expected = expected_seconds(job, jobs, rates)
        if expected is None:
            unknown.append(job)
        else:
            total += expected
    return total, unknown


def _order(jobs: list[Job]) -> list[Job]:
    """Partial runs first (finish what was started), then grid by grid in the file's order, and within a grid
    by seed (every method of the grid gets its seed 0 first), else in the grid's order. So a campaign is
    ordered by how it lists its grids: e.g. baselines, then seed 0 of every task, then seed 1."""
    states = {id(j): job_state(j)[0] for j in jobs}
    todo = [j for j in jobs if states[id(j)] in ("partial", "pending")]
    return sorted(todo, key=lambda j: (states[id(j)] != "partial", j.grid, j.seed))  # stable: the grid's order


def run_campaign(cfg: DictConfig, *, log=print) -> dict:
    """Advance the campaign ``cfg.campaign`` for at most ``cfg.hours`` (see the module docstring)."""
    try:
        check_number("hours", cfg.get("hours"), low=0.0, low_open=True, type_error=ValueError)
        for key in ("jobs", "threads"):
            check_number(key, cfg.get(key), low=1, integer=True, type_error=ValueError)
    except ValueError as err:
        raise CampaignError(str(err)) from None
    root, results = Path(cfg.root).absolute(), Path(cfg.results).absolute()
    jobs = build_jobs(cfg.campaign, root, results=results)
    selected = select_jobs(jobs, cfg.get("only"))
    deadline = time.time() + float(cfg.hours) * 3600
    chosen = f" ({len(selected)} selected by only={list(cfg.only)})" if len(selected) < len(jobs) else ""
    log(f"campaign {cfg.campaign.name}: {len(jobs)} runs{chosen}, {cfg.jobs} at a time, until "
        f"{time.strftime('%H:%M:%S', time.localtime(deadline))}\n" + status_table(jobs))
    session = _Session(cfg, selected, deadline, root, results, log, rates_from=jobs)
    previous = signal.signal(signal.SIGTERM, session.stop), signal.signal(signal.SIGINT, session.stop)
    try:
        session.run()
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
    failed = session.failed
    sync_results(jobs, root, results)
    table = status_table(jobs)
    log(table + ("\nfailed: " + "; ".join(failed) if failed else ""))
    states = [job_state(j)[0] for j in jobs]
    return {"runs": len(jobs), "done": states.count("done"), "partial": states.count("partial"),
            "pending": states.count("pending"), "running": states.count("running"), "failed": failed}


class _Session:
    """One session of a campaign: start queued runs while slots and time remain, reap the ones that end."""

    def __init__(self, cfg: DictConfig, jobs: list[Job], deadline: float, root: Path, results: Path, log, *,
                 rates_from: list[Job] | None = None) -> None:
        self.cfg, self.deadline, self.root, self.results, self.log = cfg, deadline, root, results, log
        self.queue = _order(jobs)
        self.jobs = rates_from if rates_from is not None else jobs  # every run's recorded rate informs the estimates
        self.deferred: set[str] = set()  # runs left for a later session (expected to outlast this one)
        self.running: dict[int, tuple[Job, subprocess.Popen]] = {}
        self.failed: list[str] = []
        self.stopping = False
        self.env = {**os.environ, "OMP_NUM_THREADS": str(cfg.threads), "MKL_NUM_THREADS": str(cfg.threads)}

    def stop(self, signum, frame) -> None:  # forward a stop to the runs: each checkpoints and exits
        self.stopping = True
        for _, proc in self.running.values():
            proc.send_signal(signal.SIGTERM)

    def _time_left(self) -> bool:
        return time.time() < self.deadline - float(self.cfg.min_start_s)

    def _next_fitting(self) -> Job | None:
        """The first queued run expected to finish before the deadline (taken off the queue)."""
        left = self.deadline - time.time()
        rates = {j.run_dir: _recorded_rate(j) for j in self.jobs}
        for i, job in enumerate(self.queue):
            expected = expected_seconds(job, self.jobs, rates)
            if expected is None or expected * float(self.cfg.fit_margin) <= left:
                return self.queue.pop(i)
            if job.name not in self.deferred:
                self.deferred.add(job.name)
                self.log(f"left for a later session: {job.env_id}/{job.name} (expected {expected / 60:.0f} min, "
                         f"{left / 60:.0f} min left)")
        return None

    def run(self) -> None:
        while self.queue or self.running:
            while self.queue and len(self.running) < self.cfg.jobs and not self.stopping and self._time_left():
                job = self._next_fitting()
                if job is None:
                    break
                self._launch(job)
            if not self.running:  # nothing could be started: stopping, out of time, or no run fits
                break
            time.sleep(float(self.cfg.poll_s))
            self._reap()

    def _launch(self, job: Job) -> None:
        if job_state(job)[0] not in ("partial", "pending"):
            return  # finished or taken by another process since the queue was made
        job.run_dir.mkdir(parents=True, exist_ok=True)
        resume = has_checkpoint(job.run_dir)
        with open(job.run_dir / "train.log", "a") as out:
            proc = subprocess.Popen(job.command(stop_at=self.deadline, resume=resume), stdout=out,
                                    stderr=subprocess.STDOUT, env=self.env)
        self.running[proc.pid] = (job, proc)
        self.log(f"{'resumed' if resume else 'started'} {job.env_id}/{job.name} (pid {proc.pid})")

    def _reap(self) -> None:
        for pid, (job, proc) in list(self.running.items()):
            if proc.poll() is None:
                if time.time() > self.deadline + float(self.cfg.grace_s):  # past the deadline and its grace
                    proc.send_signal(signal.SIGTERM)
                continue
            del self.running[pid]
            state, frames = job_state(job)
            if proc.returncode != 0:
                self.failed.append(f"{job.env_id}/{job.name} (exit {proc.returncode}, log {job.run_dir / 'train.log'})")
            self.log(f"{job.env_id}/{job.name}: {state} at {frames:,} frames (exit {proc.returncode})")
            sync_results([job], self.root, self.results)


def slurm_commands(cfg: DictConfig) -> list[list[str]]:
    """One Hydra multirun per (grid, env, constraint, rho0) through the submitit Slurm launcher, writing the
    same run directories as the local runner (so either can resume the other's runs)."""
    jobs = select_jobs(build_jobs(cfg.campaign, Path(cfg.root).absolute()), cfg.get("only"))
    seeds: dict[tuple, list[int]] = {}
    first: dict[tuple, Job] = {}
    for job in jobs:
        key = (job.env, job.stem, job.total_frames, job.schedule_frames, tuple(job.overrides))  # one sweep per stem
        seeds.setdefault(key, []).append(job.seed)
        first.setdefault(key, job)
    commands = []
    for key, job in first.items():
        commands.append([
            *script_command(job.algorithm), "-m",
            "hydra/launcher=submitit_slurm", f"env={job.env}", f"constraint={job.constraint}", f"rho0={job.rho0}",
            f"seed={','.join(map(str, sorted(seeds[key])))}",
            *([] if job.algorithm == RANDOM else [f"total_frames={job.total_frames}"]),
            *([] if job.schedule_frames is None else [f"schedule_frames={job.schedule_frames}"]),
            "progress_bar=false", f"hydra.sweep.dir={job.run_dir.parent}",
            f"hydra.sweep.subdir={job.stem}_seed${{seed}}", *job.run_overrides,
        ])
    return commands
