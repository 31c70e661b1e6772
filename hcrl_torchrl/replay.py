"""Proportional prioritized replay (Schaul et al. 2016) in plain PyTorch, for TorchRL replay buffers.

TorchRL's :class:`~torchrl.data.PrioritizedSampler` keeps its priorities in segment trees of its C++ extension;
where that extension does not load (a torch build other than the one the TorchRL wheel was compiled against:
``import torchrl._torchrl`` fails), the sampler cannot be built. :class:`TensorPrioritizedSampler` is the same
sampling rule on a priority tensor: O(capacity) per draw instead of O(log capacity), a few milliseconds at a
million transitions, and the same interface (``update_priority``, ``priority_weight`` in the sample info,
``dumps`` / ``loads`` for checkpoints). The ``prioritized`` entry of the scripts' ``replay_buffer/sampler``
group uses TorchRL's class where its extension loads and this one otherwise
(:func:`prioritized_sampler`).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torchrl.data.replay_buffers import Sampler, Storage

from .validation import check_number

__all__ = ["TensorPrioritizedSampler", "prioritized_sampler", "torchrl_segment_trees_load"]


def torchrl_segment_trees_load() -> bool:
    """Whether TorchRL's C++ segment trees (what its PrioritizedSampler stores priorities in) are importable."""
    from torchrl.data.replay_buffers.samplers import prioritized

    return prioritized.SumSegmentTreeFp32 is not None and prioritized.MinSegmentTreeFp32 is not None


class TensorPrioritizedSampler(Sampler):
    """Sample stored transition i with probability p_i / sum_j p_j, p_i = (|priority_i| + eps) ** alpha; a new
    transition gets the largest priority seen so far. The sample info holds ``priority_weight``
    = (p_i / min_j p_j) ** -beta, TorchRL's importance weights normalised by their maximum. Draws use torch's
    global generator (a run's checkpointed RNG state reproduces them)."""

    def __init__(self, max_capacity: int, alpha: float, beta: float, eps: float = 1e-8,
                 dtype: torch.dtype = torch.float64) -> None:
        check_number("max_capacity", max_capacity, low=1, integer=True, type_error=ValueError)
        self.alpha = check_number("alpha", alpha, low=0.0, type_error=ValueError)
        self.beta = check_number("beta", beta, low=0.0, type_error=ValueError)
        self.eps = check_number("eps", eps, low=0.0, low_open=True, type_error=ValueError)
        self.max_capacity = max_capacity
        self._priority = torch.zeros(max_capacity, dtype=dtype)
        self._max_priority = 1.0

    def _stored(self, storage: Storage) -> int:
        count = len(storage)
        if count == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        if count > self.max_capacity:
            raise RuntimeError(f"the storage holds {count} transitions, more than max_capacity={self.max_capacity}")
        return count

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        priority = self._priority[: self._stored(storage)]
        index = torch.multinomial(priority, batch_size, replacement=True)
        p_min = priority.min() if bool((priority > 0).all()) else priority[priority > 0].min()
        weight = (priority[index] / p_min).pow(-self.beta)
        return index, {"priority_weight": weight.to(torch.float32)}

    def _set_new(self, index) -> None:
        index = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        self._priority[index] = self._max_priority

    def add(self, index: int) -> None:
        self._set_new(index)

    def extend(self, index: torch.Tensor) -> None:
        self._set_new(index)

    @torch.no_grad()
    def update_priority(self, index, priority, *, storage: Storage | None = None) -> None:
        index = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        priority = torch.as_tensor(priority).detach().to("cpu", self._priority.dtype).reshape(-1)
        if priority.numel() == 1:
            priority = priority.expand(index.numel())
        if priority.numel() != index.numel():
            raise ValueError(f"update_priority: {priority.numel()} priorities for {index.numel()} indices")
        if not bool(torch.isfinite(priority).all()):
            raise ValueError(f"update_priority: non-finite priorities {priority[~torch.isfinite(priority)].tolist()}")
        keep = index >= 0  # TorchRL's writers mark entries they did not write with -1
        value = (priority[keep].abs() + self.eps).pow(self.alpha)
        self._priority[index[keep]] = value
        if value.numel():
            self._max_priority = max(self._max_priority, float(value.max()))

    @property
    def default_priority(self) -> float:
        return self._max_priority

    def _empty(self) -> None:
        self._priority.zero_()
        self._max_priority = 1.0

    def state_dict(self) -> dict:
        return {"priority": self._priority.clone(), "max_priority": self._max_priority}

    def load_state_dict(self, state_dict: dict) -> None:
        self._priority.copy_(state_dict["priority"])
        self._max_priority = float(state_dict["max_priority"])

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self._priority, path / "priority.pt")
        (path / "sampler_metadata.json").write_text(json.dumps(
            {"max_priority": self._max_priority, "alpha": self.alpha, "beta": self.beta, "eps": self.eps,
             "max_capacity": self.max_capacity}))

    def loads(self, path) -> None:
        path = Path(path)
        meta = json.loads((path / "sampler_metadata.json").read_text())
        if meta["max_capacity"] != self.max_capacity:
            raise ValueError(f"{path}: priorities of a buffer of {meta['max_capacity']} transitions, this sampler "
                             f"holds {self.max_capacity}")
        self._priority.copy_(torch.load(path / "priority.pt", weights_only=True))
        self._max_priority = float(meta["max_priority"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_capacity={self.max_capacity}, alpha={self.alpha}, beta={self.beta})"


def prioritized_sampler(max_capacity: int, alpha: float, beta: float, eps: float = 1e-8, **kwargs) -> Sampler:
    """TorchRL's :class:`~torchrl.data.PrioritizedSampler` where its segment trees load, else
    :class:`TensorPrioritizedSampler` with the same arguments (a torch build TorchRL's extension was not
    compiled for). Arguments only TorchRL's class takes (``kwargs``) are refused in the fallback."""
    if torchrl_segment_trees_load():
        from torchrl.data import PrioritizedSampler

        return PrioritizedSampler(max_capacity=max_capacity, alpha=alpha, beta=beta, eps=eps, **kwargs)
    if kwargs:
        raise ValueError(f"TorchRL's PrioritizedSampler cannot be built here (its C++ extension does not load), and "
                         f"TensorPrioritizedSampler takes no {sorted(kwargs)}")
    return TensorPrioritizedSampler(max_capacity, alpha, beta, eps)
