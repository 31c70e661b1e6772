"""Modules evaluated under parameter sets they do not hold, without TensorDict's ``to_module`` per call.

TorchRL's losses keep their networks' parameters in TensorDicts (``convert_to_functional``) and swap them into
the modules for each call with ``TensorDict.to_module``; critic ensembles are evaluated with ``torch.vmap``
over the stacked parameters. On a CPU both cost more than they need to: the swap is generic Python over the
TensorDict's tree, and vmap's batching rule for ``nn.Linear`` runs a [256, 256] layer at batch 256 slower
per net than ``F.linear`` does (bench.micro.ensemble measures both, and the SAC update with and without these
paths).

* :class:`ParamSlots` finds once where each parameter of a TensorDict lives in a module and writes a
  parameter set's tensors straight into those slots (restoring them afterwards): the same values and
  gradients as ``to_module``.
* :class:`EnsembleLoop` evaluates a module under each member of stacked parameters, one after another, and
  stacks its outputs: vmap's results (up to the kernels' rounding) with plain ``F.linear`` arithmetic.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from ..fastpath import ModuleTreeGuard

__all__ = ["EnsembleLoop", "ParamSlots"]


class ParamSlots:
    """The parameter and buffer slots of ``module`` that the keys of ``params`` name (keys mirroring the
    module's submodules, as ``TensorDict.from_module`` and ``convert_to_functional`` make them)."""

    def __init__(self, module: nn.Module, params: TensorDictBase) -> None:
        self.keys, self.slots = [], []
        for key in params.keys(include_nested=True, leaves_only=True):
            path = (key,) if isinstance(key, str) else key
            owner = module.get_submodule(".".join(path[:-1]))
            store = owner._parameters if path[-1] in owner._parameters else owner._buffers
            if path[-1] not in store:
                raise KeyError(f"{'.'.join(path)} is neither a parameter nor a buffer of {type(module).__name__}")
            self.keys.append(key)
            self.slots.append((store, path[-1]))

    def tensors(self, params: TensorDictBase) -> list[torch.Tensor]:
        return [params.get(key) for key in self.keys]

    def write(self, tensors) -> None:
        for (store, name), tensor in zip(self.slots, tensors):
            store[name] = tensor

    @contextmanager
    def bound(self, tensors):
        """The module computes with ``tensors`` (in :meth:`tensors`' order) inside the block."""
        saved = [store[name] for store, name in self.slots]
        self.write(tensors)
        try:
            yield
        finally:
            self.write(saved)


class EnsembleLoop:
    """``EnsembleLoop(module, params)(td, params) -> TensorDict [n, *td.batch_size]`` of the module's out_keys,
    ``params`` stacked along a leading dim n (any TensorDict of the same keys at call time: the online, target
    or detached copies). Members are evaluated in order, each with its own random draws (vmap's
    ``randomness="different"``)."""

    def __init__(self, module: nn.Module, params: TensorDictBase) -> None:
        self.module, self.slots = module, ParamSlots(module, params)
        self.out_keys = list(module.out_keys)
        self._guard = ModuleTreeGuard(module)

    def __call__(self, td: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        if self._guard.changed():  # a submodule swapped since: find the slots again (as to_module would)
            self.slots, self.out_keys, self._guard = ParamSlots(self.module, params), list(self.module.out_keys), \
                ModuleTreeGuard(self.module)
        # unbind: one backward node per stacked tensor, whose backward stacks the members' gradients (indexing
        # would zero-fill a full-size gradient per member)
        members = list(zip(*(tensor.unbind(0) for tensor in self.slots.tensors(params))))
        outputs = []
        for member in members:
            with self.slots.bound(member):
                outputs.append(self.module(td.copy()))
        first = outputs[0]
        stacked = {key: torch.stack([out.get(key) for out in outputs]) for key in self.out_keys
                   if first.get(key, None) is not None}
        return TensorDict(stacked, batch_size=[len(members), *td.batch_size], device=td.device)
