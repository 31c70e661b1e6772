"""The original Safety-Gymnasium behind the same interface: one flag away from the native tasks.

TorchRL's ``SafetyGymnasiumEnv`` / ``SafetyGymnasiumWrapper`` fold the 6-tuple step
``(obs, reward, cost, terminated, truncated, info)`` into a tensordict with ``cost`` as a float64 scalar
observation; :class:`~hcrl_torchrl.envs.transforms.CostToReward` normalises it to the convention of every
hcrl_torchrl env (float32 [..., 1] in the reward spec), and the episode totals are added.
"""

from __future__ import annotations

import functools

from torchrl.envs import Compose, DoubleToFloat, TransformedEnv

from .transforms import CostToReward, episode_totals

__all__ = ["INSTALL_HINT", "safety_gymnasium_available", "wrap_safety_gymnasium"]

INSTALL_HINT = (
    "Safety-Gymnasium 1.0.0 (the latest release) needs Python 3.10, gymnasium 0.28.1 and mujoco 2.3.3: in a "
    "Python 3.10 environment run `pip install 'numpy<2' gymnasium==0.28.1 mujoco==2.3.3 jinja2 markupsafe "
    "xmltodict pyyaml imageio && pip install --no-deps safety-gymnasium==1.0.0 gymnasium-robotics==1.2.2 "
    "pettingzoo==1.23.1` (docs/envs.md), or use backend='native'"
)


@functools.lru_cache(maxsize=1)
def _import_error() -> str | None:
    try:
        import safety_gymnasium  # noqa: F401
    except Exception as err:  # it fails with TypeError/AttributeError on Python >= 3.11, not only ImportError
        return f"{type(err).__name__}: {err}"
    return None


def safety_gymnasium_available() -> bool:
    return _import_error() is None


def wrap_safety_gymnasium(env, *, device="cpu", seed: int | None = None) -> TransformedEnv:
    """A cost-aware TorchRL env from a Safety-Gymnasium id (needs the package) or a 6-tuple env instance."""
    from torchrl.envs.libs.safety_gymnasium import SafetyGymnasiumEnv, SafetyGymnasiumWrapper

    if isinstance(env, str):
        error = _import_error()
        if error is not None:
            raise ImportError(f"backend='safety-gymnasium' could not import safety_gymnasium ({error}). {INSTALL_HINT}")
        base = SafetyGymnasiumEnv(env, device=device)
    else:
        base = SafetyGymnasiumWrapper(env=env, device=device)
    out = TransformedEnv(base, Compose(DoubleToFloat(in_keys=["observation"]), CostToReward(), episode_totals()))
    if seed is not None:
        out.set_seed(seed)
    return out
