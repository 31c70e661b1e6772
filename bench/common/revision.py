"""Load a module of the package as another git revision defines it, beside the current one (the A/B benches)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

from bench.common import ROOT


def module_of(revision: str, path: str, workdir: Path):
    """The module ``path`` (e.g. ``hcrl_torchrl/optim.py``) of ``revision``, loaded under a name of its own; its
    relative imports resolve against the installed package (the working tree's other modules)."""
    source = subprocess.run(["git", "show", f"{revision}:{path}"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout
    package = ".".join(Path(path).with_suffix("").parts[:-1])
    name = f"{package}._{Path(path).stem}_{abs(hash(revision))}"
    file = workdir / f"{name.split('.')[-1]}.py"
    file.write_text(source)
    spec = importlib.util.spec_from_file_location(name, file, submodule_search_locations=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = package
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
