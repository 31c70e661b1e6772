import ctypes.util
import os

# MuJoCo picks its OpenGL backend when it is imported; headless machines (CI) render through EGL, where the
# EGL library exists (elsewhere the rendering tests skip themselves)
if not os.environ.get("DISPLAY") and ctypes.util.find_library("EGL"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra.core.config_store import ConfigStore  # noqa: E402
from hypothesis import settings  # noqa: E402

# property tests draw the same examples on every run (CI included): a failure reproduces, and a pass is not luck
settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")

CONF = Path(__file__).resolve().parents[1] / "conf"


@pytest.fixture(autouse=True, scope="module")
def _config_store(request):
    """Importing torchrl.trainers.algorithms.configs (tests/test_torchrl_trainer.py and tests/test_model_zoo.py do,
    as TorchRL's train.py does) registers TorchRL's structured configs in Hydra's ConfigStore, among them
    logger/csv and logger/wandb, whose schemas our scripts' logger entries of the same names do not merge with.
    Outside the modules that use TorchRL's configs (``USES_TORCHRL_CONFIGS``), the store's entries that share a
    group and name with one of our conf/ files are hidden, so our configs compose as in a process of our
    scripts (docs/training.md names the clash)."""
    hidden = {}
    if not getattr(request.module, "USES_TORCHRL_CONFIGS", False):
        repo = ConfigStore.instance().repo
        for path in CONF.glob("*/*.yaml"):
            group = repo.get(path.parent.name)
            if isinstance(group, dict) and path.name in group:
                hidden[(path.parent.name, path.name)] = group.pop(path.name)
    yield
    repo = ConfigStore.instance().repo
    for (group, name), node in hidden.items():
        repo[group][name] = node


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run the tests marked slow (long fault runs)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
