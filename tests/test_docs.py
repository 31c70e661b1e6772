"""The runnable examples in the docstrings and in the Markdown docs are part of the test suite."""

import doctest
import importlib
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

MODULES = ["hcrl_torchrl.harmonic", "hcrl_torchrl.backward", "hcrl_torchrl.optim", "hcrl_torchrl.multipliers",
           "hcrl_torchrl.objectives.sac", "hcrl_torchrl.objectives.ppo"]


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), flags=re.S | re.M)


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.filterwarnings("ignore::UserWarning", "ignore::FutureWarning")
@pytest.mark.parametrize("path", [p for p in DOCS if python_blocks(p)], ids=lambda p: p.name)
def test_markdown_python_blocks_run(path, tmp_path, monkeypatch, capsys):
    """Every ```python block of README.md and docs/*.md runs; the blocks of one page share a namespace, in
    order, as a reader pasting them would."""
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    for i, block in enumerate(python_blocks(path)):
        exec(compile(block, f"{path.name}[block {i}]", "exec"), namespace)


def test_every_page_with_code_is_checked():
    assert {p.name for p in DOCS if python_blocks(p)} >= {"README.md", "objectives.md", "torchrl_pipelines.md"}


def test_every_python_block_asserts_its_outcome():
    """A block that only runs cannot catch a doc that drifted from the code: each states its outcome."""
    silent = [f"{p.name}[block {i}]" for p in DOCS for i, b in enumerate(python_blocks(p))
              if not re.search(r"^\s*assert |pytest\.raises", b, flags=re.M)]
    assert not silent, silent


def test_the_architecture_import_graph_is_the_codes():
    """docs/architecture.md's import graph is what tools/import_graph.py reads from the code now, and the reader
    sees an import (a lazy one too) that a module adds."""
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
    graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(graph)
    edges = graph.edges()
    assert "harmonic" in edges["backward"] and "backward" in edges["optim"]
    assert not edges["harmonic"] - {"validation"}  # the maths core stays light
    text = (ROOT / "docs" / "architecture.md").read_text()
    assert graph.current_block(text) == graph.render(edges), "run python tools/import_graph.py --write"
