"""What the bench scripts share: paths, the timing helpers (:mod:`.timing`), the workloads (:mod:`.workloads`)
and the git-revision loader (:mod:`.revision`)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
"""The repository root (the folder holding bench/, conf/, tools/)."""

CONF = ROOT / "conf"


def tool(name: str):
    """The script ``tools/<name>.py`` as a module, loaded by path (tools/ is not a package, and putting it on
    ``sys.path`` would let its file names shadow other modules)."""
    path = ROOT / "tools" / f"{name}.py"
    module_name = f"_bench_tool_{name}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module
