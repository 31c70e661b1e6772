"""Adds ``pkg://hcrl_torchrl.trainers.conf`` to every Hydra app's config search path once hcrl_torchrl is installed,
so that TorchRL's unmodified ``train.py`` (or any Hydra app) can select ``loss: lagrangian_sac``,
``optimizer: harmonic``, ``trainer: lagrangian_sac``, ... (Hydra discovers plugins in the ``hydra_plugins``
namespace package)."""

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

CONFIG_PACKAGE = "pkg://hcrl_torchrl.trainers.conf"


class HcrlTorchrlSearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        search_path.append(provider="hcrl_torchrl", path=CONFIG_PACKAGE)
