"""The runnable examples in the docstrings are part of the test suite."""

import doctest
import importlib

import pytest

MODULES = ["hcrl_torchrl.harmonic", "hcrl_torchrl.optim", "hcrl_torchrl.multipliers",
           "hcrl_torchrl.objectives.sac", "hcrl_torchrl.objectives.ppo"]


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
