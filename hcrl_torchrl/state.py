"""Snapshots of what a run's future depends on besides its weights, as tensors and plain values.

Everything here returns dicts of tensors, numbers, strings and lists, which ``torch.load(...,
weights_only=True)`` reads back without unpickling any object: the global RNGs (Python, numpy, torch CPU
and CUDA), numpy generators (legacy ``RandomState`` and ``Generator``), and MuJoCo's integration state (with the derived quantities envs read between steps).
Restoring a snapshot makes the next draws / the next ``mj_step`` bitwise identical to those of the process
it was taken in.
"""

from __future__ import annotations

import json
import random

import mujoco
import numpy as np
import torch

__all__ = ["global_rng_state", "set_global_rng_state", "random_state", "set_random_state", "generator_state",
           "set_generator_state", "mujoco_state", "set_mujoco_state"]

def random_state(rs: np.random.RandomState | tuple) -> dict:
    """A legacy ``RandomState`` (or its ``get_state()`` tuple) as tensors and plain values."""
    name, keys, pos, has_gauss, cached = rs.get_state() if isinstance(rs, np.random.RandomState) else rs
    return {"name": name, "keys": torch.from_numpy(np.asarray(keys).astype(np.int64)), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}


def _random_state_tuple(state) -> tuple:
    if isinstance(state, tuple):  # a checkpoint of an earlier version: numpy's own tuple
        return state
    return (state["name"], state["keys"].numpy().astype(np.uint32), state["pos"], state["has_gauss"],
            state["cached_gaussian"])


def set_random_state(rs: np.random.RandomState, state) -> None:
    rs.set_state(_random_state_tuple(state))


def generator_state(gen: np.random.Generator | None) -> str | None:
    """A numpy ``Generator``'s bit-generator state as JSON (its 128-bit integers do not fit a tensor)."""
    return None if gen is None else json.dumps(gen.bit_generator.state)


def set_generator_state(gen: np.random.Generator, state: str) -> None:
    gen.bit_generator.state = json.loads(state)


def global_rng_state() -> dict:
    """Python's, numpy's and torch's global RNG states (CUDA's per device, when CUDA is initialised)."""
    state = {"python": random.getstate(), "numpy": random_state(np.random.get_state()),
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_global_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(_random_state_tuple(state["numpy"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # time, qpos, qvel, act, warm start, controls, mocap, ...
# derived quantities of the last step that envs read before stepping again (Ant's torso position, Humanoid's
# centre of mass, contact forces in observations); all sized by the model, recomputed by every mj_step
_MJ_DERIVED = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis", "geom_xpos", "geom_xmat", "site_xpos",
               "site_xmat", "subtree_com", "subtree_linvel", "subtree_angmom", "cinert", "cdof", "cvel", "cacc",
               "cfrc_int", "cfrc_ext", "qfrc_actuator", "actuator_force", "actuator_length", "actuator_velocity",
               "sensordata", "ten_length", "ten_velocity", "energy")


def mujoco_state(model: mujoco.MjModel, data: mujoco.MjData) -> dict:
    """MuJoCo's integration state (``mjSTATE_INTEGRATION``: what ``mj_step`` reads, warm start included), the
    derived quantities envs read between steps, and the warning counters (some envs compare them)."""
    flat = np.empty(mujoco.mj_stateSize(model, _MJ_STATE))
    mujoco.mj_getState(model, data, flat, _MJ_STATE)
    return {"integration": torch.from_numpy(flat),
            "derived": {name: torch.from_numpy(getattr(data, name).copy()) for name in _MJ_DERIVED},
            "warnings": [int(w.number) for w in data.warning]}


def set_mujoco_state(model: mujoco.MjModel, data: mujoco.MjData, state: dict) -> None:
    flat = state["integration"].numpy()
    if flat.size != mujoco.mj_stateSize(model, _MJ_STATE):
        raise ValueError(f"a MuJoCo state of {flat.size} numbers does not fit this model "
                         f"({mujoco.mj_stateSize(model, _MJ_STATE)}): a snapshot of another task?")
    mujoco.mj_setState(model, data, flat, _MJ_STATE)
    mujoco.mj_forward(model, data)  # consistent contacts and constraints for the restored state
    for name, saved in state["derived"].items():
        getattr(data, name)[...] = saved.numpy()  # then the derived values exactly as the last step left them
    for warning, number in zip(data.warning, state["warnings"]):
        warning.number = number
