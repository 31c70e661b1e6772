"""The bench suite's own machinery: the report's generated blocks, the one interleaved-timing loop, the layout."""

import ast
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # bench/ is a package of the checkout, not of the installed library

from bench import record, report  # noqa: E402
from bench.common.timing import Clock, interleave, mean_ms, require_attributes  # noqa: E402

BENCH = ROOT / "bench"
SCRIPTS = sorted(p for p in BENCH.rglob("*.py") if "__pycache__" not in p.parts)

ENTRY = {"name": "toy", "module": "bench.micro.toy", "args": ["--repeats", "3"],
         "command": "OMP_NUM_THREADS=1 python -m bench.micro.toy --repeats 3", "date": "2026-12-20T10:00:00+00:00",
         "git_revision": "0123456789abcdef", "git_dirty": False, "torch": "2.13.0+cpu", "torch_threads": 2,
         "omp_num_threads": "1", "cpus": 2, "machine": "Linux", "python": "3.12", "wall_s": 12.3,
         "result": {"ratio": 1.25, "label": "a|b", "ms": {"lag": 3.5, "hlag": 4.0}, "us": {"lag": 1, "hlag": 2},
                    "none": None}}

DOC = """# Results

Hand-written text that stays.

<!-- bench:toy begin -->
stale generated text
<!-- bench:toy end -->

More hand-written text, `python -m bench.micro.toy`.
"""


def test_report_renders_a_block_between_its_markers_and_leaves_the_rest():
    new = report.update(DOC, {"toy": ENTRY})
    before, block, after = re.split(r"<!-- bench:toy (?:begin|end) -->\n", new)
    assert before == DOC.split("<!-- bench:toy begin -->")[0]
    assert after == DOC.split("<!-- bench:toy end -->\n")[1]
    assert "stale" not in block
    assert "`OMP_NUM_THREADS=1 python -m bench.micro.toy --repeats 3`: recorded 2026-12-20 at 0123456" in block
    assert "python -m bench.record toy" in block
    assert "| ratio | 1.25 |" in block and "| label | a\\|b |" in block and "| none | – |" in block
    # nested objects with the same keys share one table, a row each
    assert "|  | lag | hlag |" in block and "| ms | 3.5 | 4.0 |" in block and "| us | 1 | 2 |" in block
    assert report.update(new, {"toy": ENTRY}) == new  # regenerating is stable


def test_report_refuses_a_block_with_no_recorded_result(tmp_path):
    with pytest.raises(report.MissingResult, match=r"bench:toy.*python -m bench\.record toy"):
        report.update(DOC, {})
    assert report.update(DOC, {}, only={"other"}) == DOC  # --only leaves the other blocks alone
    doc = tmp_path / "RESULTS.md"
    doc.write_text(DOC)
    assert report.main(["--doc", str(doc), "--results", str(tmp_path / "results")]) == 2
    assert doc.read_text() == DOC
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "toy.json").write_text(json.dumps(ENTRY))
    assert report.main(["--doc", str(doc), "--results", str(tmp_path / "results"), "--check"]) == 1
    assert report.main(["--doc", str(doc), "--results", str(tmp_path / "results")]) == 0
    assert "| ratio | 1.25 |" in doc.read_text()
    assert report.main(["--doc", str(doc), "--results", str(tmp_path / "results"), "--check"]) == 0


@pytest.mark.parametrize("text, message", [
    ("<!-- bench:a begin -->\n", "never ends"),
    ("<!-- bench:a end -->\n", "no block is open"),
    ("<!-- bench:a begin -->\n<!-- bench:b begin -->\n", "inside the block bench:a"),
    ("<!-- bench:a begin -->\n<!-- bench:b end -->\n", "bench:a is the block open"),
])
def test_report_refuses_unpaired_markers(text, message):
    with pytest.raises(report.ReportError, match=message):
        report.update(text, {})


def test_results_md_blocks_are_registered_recordings():
    names = [name for name, _, _ in report.blocks(report.DOC.read_text())]
    assert names, "docs/RESULTS.md has no generated blocks"
    assert set(names) <= set(record.RECORDINGS), set(names) - set(record.RECORDINGS)
    for name in names:  # a recording's module exists
        assert (ROOT / (record.RECORDINGS[name].module.replace(".", "/") + ".py")).exists(), name


def test_record_reads_the_last_json_line():
    assert record.last_json_line('progress\n{"a": 1}\n\n', "x") == {"a": 1}
    with pytest.raises(record.RecordError, match="not a JSON object"):
        record.last_json_line('{"a": 1}\ndone\n', "x")
    with pytest.raises(record.RecordError, match="not a JSON object"):
        record.last_json_line("[1, 2]\n", "x")


def test_interleave_runs_every_variant_equally_often_in_varied_orders():
    calls = []
    variants = {name: (lambda name=name: calls.append(name) or len(calls)) for name in "abcd"}
    samples = interleave(variants, 12, warmup=2)
    assert calls[:8] == list("abcd") * 2  # warm-up rounds in the given order, dropped
    assert {k: len(v) for k, v in samples.items()} == dict.fromkeys("abcd", 12)
    assert all(sorted(order) == list("abcd") for order in samples.orders)
    assert len(set(samples.orders)) > 1 and len({order[0] for order in samples.orders}) > 1
    assert [c for c in calls[8:]] == [name for order in samples.orders for name in order]
    assert samples.medians(lambda s: -s)["a"] < 0

    alternate = interleave({"x": lambda: 1.0, "y": lambda: 2.0}, 4, order="alternate")
    assert alternate.orders == [("x", "y"), ("y", "x")] * 2 and alternate.medians() == {"x": 1.0, "y": 2.0}
    with pytest.raises(ValueError):
        interleave(variants, 0)
    with pytest.raises(ValueError):
        interleave(variants, 3, order="fixed")


def test_clock_refuses_what_it_cannot_time():
    class Owner:
        def piece(self):
            return 1

    owner, clock = Owner(), Clock()
    with pytest.raises(AttributeError, match="Owner object has no gone, missing"):
        require_attributes(owner, ["piece", "gone", "missing"], "why")
    with pytest.raises(AttributeError, match=r"Owner object\.gone does not exist"):
        clock.wrap(owner, "gone", "g")
    restore = clock.wrap(owner, "piece", "p")
    with pytest.raises(RuntimeError, match=r"Owner object\.piece"):
        clock.require_called()
    sample = clock.sampler(owner.piece)()
    clock.require_called()
    restore()
    assert set(sample) == {"p"} and mean_ms([sample, sample], 2) == {"p": round(sample["p"] * 1e3, 3)}


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((alias.name, 0) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            yield node.module or "", node.level


def test_no_bench_script_imports_another_as_a_top_level_module():
    """Shared code lives in bench/common and is imported as ``bench.common...``; no bench file is imported by its
    bare name (``from harmonic import ...``, ``import _timing``), which works only from inside bench/."""
    local = {p.stem for p in SCRIPTS} | {p.name for p in BENCH.iterdir() if p.is_dir()}
    bad = [(p.relative_to(ROOT).as_posix(), module) for p in SCRIPTS for module, level in _imports(p)
           if level == 0 and module.split(".")[0] in local - {"bench"}]
    assert not bad, bad
    hacks = [p.relative_to(ROOT).as_posix() for p in SCRIPTS if re.search(r"sys\.path\.(insert|append)", p.read_text())]
    assert not hacks, hacks


def test_every_script_is_run_as_a_module_of_the_suite():
    """Every bench script's docstring shows ``python -m bench.<kind>.<name>`` (the plain file that OmniSafe's
    Python runs, bench/peer/omnisafe_side.py, shows that)."""
    for path in SCRIPTS:
        if path.name == "__init__.py" or path.parent.name == "common":
            continue
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if path.name == "omnisafe_side.py":
            assert "bin/python bench/peer/omnisafe_side.py" in doc
            assert not [m for m, _ in _imports(path) if m.split(".")[0] in ("bench", "hcrl_torchrl")]
        else:
            assert f"python -m {module}" in doc, path


#: the idioms of a hand-written interleaving loop: a shuffle of the variants, or an order reversed every other round
INTERLEAVE_IDIOMS = re.compile(r"\.shuffle\(|random\.Random\(|%\s*2\b|\[::\s*-1\]|\[::\s*1 if|reversed\(")
TIMERS = {"median_time", "perf_counter", "per_call"}


def _timer_calls(node) -> int:
    return sum(1 for n in ast.walk(node) if isinstance(n, ast.Call)
               and (getattr(n.func, "id", None) in TIMERS or getattr(n.func, "attr", None) in TIMERS))


def test_only_the_shared_helper_interleaves():
    """The one interleaving loop is ``bench.common.timing.interleave``. Outside it no file uses the idioms of one
    (shuffling the variants, reversing the order every other round), and no loop over rounds (``for _ in
    range(...)``) times two things, or times inside a loop over variants. A heuristic, not a proof for every
    conceivable loop: run on bench/ as it was before bench.common.timing, it flags every hand-written interleave
    there but the two profiles' (whose loops timed through a Clock)."""
    timing = BENCH / "common" / "timing.py"
    idioms = [p.relative_to(ROOT).as_posix() for p in SCRIPTS
              if p != timing and INTERLEAVE_IDIOMS.search(p.read_text())]
    assert not idioms, idioms
    loops = []
    for path in SCRIPTS:
        if path == timing:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.For) and isinstance(node.iter, ast.Call)
                    and getattr(node.iter.func, "id", None) == "range"):
                continue
            inner = [n for n in ast.walk(node) if isinstance(n, ast.For) and n is not node and _timer_calls(n)]
            if _timer_calls(node) >= 2 or inner:
                loops.append(f"{path.relative_to(ROOT).as_posix()}:{node.lineno}")
    assert not loops, loops
    uses = [p.relative_to(ROOT).as_posix() for p in SCRIPTS if "interleave(" in p.read_text()]
    assert len(uses) >= 12, uses  # every A/B, side-by-side and peer timing goes through it
