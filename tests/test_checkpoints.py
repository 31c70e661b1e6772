"""Checkpoints load with weights_only=True: tensors and plain containers only; bad files named, never run."""

import os
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from hcrl_torchrl.training.run import _numpy_rng_state, _set_numpy_rng_state, load_checkpoint


class RunsCode:
    """An object whose unpickling would call os.system."""

    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def test_rng_states_round_trip_through_a_safe_checkpoint(tmp_path):
    np.random.seed(3)
    random.seed(4)
    torch.save({"numpy": _numpy_rng_state(), "python": random.getstate(), "torch": torch.get_rng_state()},
               tmp_path / "c.pt")
    expected = (np.random.rand(4), random.random())
    state = load_checkpoint(tmp_path / "c.pt")
    _set_numpy_rng_state(state["numpy"])
    random.setstate(state["python"])
    assert np.array_equal(np.random.rand(4), expected[0]) and random.random() == expected[1]


def test_a_checkpoint_carrying_a_pickled_object_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    torch.save({"agent": RunsCode()}, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match=r"evil.pt holds objects other than tensors .*(?i:unsupported global)"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not Path("PWNED").exists()


def test_a_truncated_checkpoint_is_named(tmp_path):
    torch.save({"x": torch.zeros(1000)}, tmp_path / "ok.pt")
    (tmp_path / "cut.pt").write_bytes((tmp_path / "ok.pt").read_bytes()[:200])
    with pytest.raises(ValueError, match=r"cut.pt is not a readable checkpoint"):
        load_checkpoint(tmp_path / "cut.pt")
