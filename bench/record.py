"""Run benches and keep each one's final JSON line, with how and where it was measured, in bench/results/NAME.json.

    python -m bench.record NAME [NAME ...]        # recordings registered below (--list shows them)
    python -m bench.record NAME -- ARG [ARG ...]  # one recording with other arguments (an A/B's revisions)

A NAME is an entry of :data:`RECORDINGS`: a bench module and its arguments. Each runs as
``python -m MODULE ARGS`` from the repository root, one after the other, with ``OMP_NUM_THREADS=1`` unless the
caller's environment sets it; its output shows as it comes, and its last line must be a JSON object. The file
keeps that object under ``"result"``, with the command, the date, the git revision (and whether the tree had
uncommitted changes), torch's version and default thread count in the bench's environment, the CPU count and
the wall time. ``python -m bench.report`` turns the files into the generated blocks of docs/RESULTS.md. Record
on a quiet machine: the figures are timings.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from bench.common import ROOT

RESULTS = ROOT / "bench" / "results"


@dataclass(frozen=True)
class Recording:
    module: str
    args: tuple[str, ...] = ()
    needs: str = ""  # the arguments a run must be given after ``--`` (an A/B's revisions), empty when none


RECORDINGS = {
    "harmonic": Recording("bench.micro.harmonic"),
    "harmonic_k": Recording("bench.micro.harmonic_k"),
    "ppo_floor": Recording("bench.micro.ppo_floor", ("--repeats", "3")),
    "ppo_e2e": Recording("bench.micro.ppo_floor", needs="--e2e 2 --num-envs 16 --base-root DIR"),
    "envs": Recording("bench.micro.envs"),
    "train_step": Recording("bench.micro.train_step"),
    "train_step_adam": Recording("bench.micro.train_step", ("--repeats", "5", "--adam")),
    "train_step_compile": Recording("bench.micro.train_step", ("--repeats", "5", "--compile")),
    "train_step_functional": Recording("bench.micro.train_step", ("--repeats", "5", "--functional")),
    "ensemble": Recording("bench.micro.ensemble", ("--repeats", "3")),
    "collect": Recording("bench.micro.collect", ("--repeats", "3")),
    "collect_64x64_tanh": Recording("bench.micro.collect", ("--repeats", "3", "--hidden", "64", "64",
                                                            "--activation", "tanh")),
    "collect_physics": Recording("bench.micro.collect", ("--physics", "--repeats", "5")),
    "collect_parallel": Recording("bench.micro.collect", ("--repeats", "3", "--parallel", "2")),
    "profile_wrapper": Recording("bench.profile.wrapper"),
    "profile_wrapper_k2": Recording("bench.profile.wrapper", ("--costs", "2")),
    "profile_ppo_minibatch": Recording("bench.profile.ppo_minibatch"),
    "peer_ppo": Recording("bench.peer.vs_omnisafe", ("--algo", "ppo", "--repeats", "3")),
    "peer_ppo_compile": Recording("bench.peer.vs_omnisafe", ("--algo", "ppo", "--repeats", "3", "--compile")),
    "peer_sac": Recording("bench.peer.vs_omnisafe", ("--algo", "sac", "--repeats", "3", "--updates", "400")),
    "loop_choice": Recording("bench.peer.loop_choice"),
    "planar_ablation": Recording("bench.learning.planar_ablation"),
    # the learning benches resume from the runs under --out: remove that folder for a fresh recording
    "quick": Recording("bench.learning.quick", ("--out", "bench_runs/record/quick")),
    "learn": Recording("bench.learning.learn", ("--out", "bench_runs/record/learn")),
    "learn_point_goal1": Recording("bench.learning.learn", ("--env", "point_goal1", "--algos", "ppo",
                                                            "--ppo-frames", "100000", "--seeds", "0", "1",
                                                            "--out", "bench_runs/record/learn_point_goal1")),
    "wrapper_ab": Recording("bench.ab.wrapper", needs="REV [REV ...] [--repeats N]"),
    "ppo_loss_ab": Recording("bench.ab.ppo_loss", needs="REV [REV ...] [--repeats N] [--hidden ...]"),
    "gram_ab": Recording("bench.ab.gram", needs="--baseline REV [--repeats N]"),
    "collect_ab": Recording("bench.micro.collect", needs="--baseline REV [--frames N ...]"),
}


class RecordError(RuntimeError):
    pass


def last_json_line(output: str, what: str) -> dict:
    """The JSON object on the last non-empty line of ``output``."""
    lines = [line for line in output.splitlines() if line.strip()]
    try:
        result = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError) as err:
        raise RecordError(f"{what}: its last line is not a JSON object ({err})") from None
    if not isinstance(result, dict):
        raise RecordError(f"{what}: its last line is {type(result).__name__}, not a JSON object")
    return result


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def _environment() -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _torch_facts(env: dict) -> tuple[str, int]:
    """torch's version and default thread count in the benches' environment."""
    probe = subprocess.run([sys.executable, "-c", "import torch; print(torch.__version__, torch.get_num_threads())"],
                           cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout.split()
    return probe[0], int(probe[1])


def record(name: str, args: tuple[str, ...], results: Path = RESULTS) -> Path:
    """Run recording ``name`` with ``args`` and write ``results/<name>.json``; returns its path."""
    recording = RECORDINGS[name]
    env = _environment()
    torch_version, torch_threads = _torch_facts(env)
    cmd = [sys.executable, "-m", recording.module, *args]
    shown = f"OMP_NUM_THREADS={env['OMP_NUM_THREADS']} python -m {recording.module} {shlex.join(args)}".rstrip()
    print(f"== {name}: {shown}", flush=True)
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True, bufsize=1)
    lines = []
    for line in proc.stdout:
        sys.stdout.write(line)
        lines.append(line)
    if proc.wait() != 0:
        raise RecordError(f"{name}: `{shown}` exited with {proc.returncode}; nothing recorded")
    wall = time.perf_counter() - start
    again = f"python -m bench.record {name}" + ("" if args == recording.args else f" -- {shlex.join(args)}")
    entry = {
        "name": name, "module": recording.module, "args": list(args), "command": shown, "record_command": again,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "git_revision": _git("rev-parse", "HEAD"), "git_dirty": bool(_git("status", "--porcelain")),
        "torch": torch_version, "torch_threads": torch_threads, "omp_num_threads": env["OMP_NUM_THREADS"],
        "cpus": os.cpu_count(), "machine": platform.platform(), "python": platform.python_version(),
        "wall_s": round(wall, 1), "result": last_json_line("".join(lines), name),
    }
    results.mkdir(parents=True, exist_ok=True)
    path = results / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(entry, indent=1) + "\n")
    tmp.replace(path)
    print(f"== {name}: recorded in {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}", flush=True)
    return path


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    extra: tuple[str, ...] | None = None
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], tuple(argv[cut + 1:])
    usage = "python -m bench.record [--list] [--results DIR] NAME [NAME ...] [-- ARG ...]"
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], usage=usage)
    parser.add_argument("names", nargs="*", metavar="NAME")
    parser.add_argument("--list", action="store_true", help="list the recordings and their commands")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the files go (default bench/results)")
    args = parser.parse_args(argv)
    if args.list or not args.names:
        for name, rec in RECORDINGS.items():
            print(f"{name:24s} python -m {rec.module} {rec.needs or shlex.join(rec.args)}".rstrip())
        return
    unknown = [n for n in args.names if n not in RECORDINGS]
    if unknown:
        parser.error(f"unknown recordings {unknown}; choose from {sorted(RECORDINGS)}")
    if extra is not None and len(args.names) != 1:
        parser.error("arguments after -- go with exactly one NAME")
    for name in args.names:
        if RECORDINGS[name].needs and not extra:
            parser.error(f"{name} needs arguments: python -m bench.record {name} -- {RECORDINGS[name].needs}")
    for name in args.names:
        try:
            record(name, extra if extra is not None else RECORDINGS[name].args, args.results)
        except RecordError as err:
            raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main()
