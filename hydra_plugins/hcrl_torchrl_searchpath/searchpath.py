"""Adds ``pkg://hcrl_torchrl.trainers.conf`` to every Hydra app's config search path once hcrl_torchrl is installed,
so that TorchRL's unmodified ``train.py`` (or any Hydra app) can select ``loss: lagrangian_sac``,
``optimizer: harmonic``, ``trainer: lagrangian_sac``, ... (Hydra discovers plugins in the ``hydra_plugins``
namespace package). hcrl_torchrl's own scripts (configs in ``hcrl_torchrl/conf``) are left alone: their
``env`` / ``transform`` groups hold entries of another shape, and their ``--help`` lists only what they take."""

import importlib.util
import os
from urllib.parse import urlparse

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

CONFIG_PACKAGE = "pkg://hcrl_torchrl.trainers.conf"
SCRIPTS_PACKAGES = ("pkg://hcrl_torchrl.conf", "pkg://hcrl_torchrl/conf")  # how Hydra names the scripts' config_path="../conf" of hcrl_torchrl.cli


def _scripts_conf_dirs() -> set[str]:
    spec = importlib.util.find_spec("hcrl_torchrl")  # locates the package without importing it (no torch)
    return {os.path.realpath(os.path.join(d, "conf")) for d in (spec.submodule_search_locations or [])} if spec else set()


def _is_scripts_app(search_path: ConfigSearchPath) -> bool:
    own = _scripts_conf_dirs()
    for element in search_path.get_path():
        path = (element.path or "").rstrip("/")
        if element.provider == "main" and path in SCRIPTS_PACKAGES:
            return True
        if element.provider == "main" and not path.startswith("pkg://"):
            local = urlparse(path).path if path.startswith("file://") else path
            if os.path.realpath(local) in own:
                return True
    return False


class HcrlTorchrlSearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        if not _is_scripts_app(search_path):
            search_path.append(provider="hcrl_torchrl", path=CONFIG_PACKAGE)
