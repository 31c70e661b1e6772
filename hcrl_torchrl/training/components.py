"""TorchRL's parts of a training run, built from the scripts' config groups: the collector (``collector=``), the
replay buffer with its storage and sampler (``replay_buffer/storage=``, ``replay_buffer/sampler=``) and the env
transforms (``transform=[...]``). Each group entry names a TorchRL class as ``_target_``; its other keys are that
class's arguments, the run supplies the rest (env, policy, budget, device). :func:`check_components` refuses a
bad entry before anything is written."""

from __future__ import annotations

import functools

import torch
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import BaseCollector
from torchrl.collectors import MultiCollector as _MultiCollector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, PrioritizedSampler, ReplayBuffer
from torchrl.data.replay_buffers import Sampler, Storage
from torchrl.envs import Transform, TransformedEnv

from ..replay import TensorPrioritizedSampler
from ..validation import check_number

__all__ = ["DEFAULT_COLLECTOR", "build_transforms", "check_components", "collects_in_workers", "eval_transforms",
           "is_prioritized", "make_collector", "make_replay_buffer", "make_training_env", "sync_eval_transforms",
           "training_transforms", "worker_env_factory", "worker_seed"]

DEFAULT_COLLECTOR = {"_target_": "torchrl.collectors.Collector"}
_REPLAY_BUFFER = {"_target_": "torchrl.data.ReplayBuffer", "batch_size": 256,
                  "storage": {"_target_": "torchrl.data.LazyTensorStorage", "max_size": 1_000_000},
                  "sampler": {"_target_": "torchrl.data.RandomSampler"}}
_WORKER_SEED_STRIDE = 100_000


def worker_seed(seed: int, worker: int) -> int:
    """The seed of collector worker ``worker``'s env (worker 0: the run's seed)."""
    return seed + _WORKER_SEED_STRIDE * worker


def _node(cfg: DictConfig, key: str, default: dict | None) -> dict:
    node = cfg.get(key)
    return dict(default or {}) if node is None else OmegaConf.to_container(node, resolve=True)


def _class(where: str, node: dict, base: type):
    """What ``node['_target_']`` names: a ``base`` subclass, or a factory function (whose result is checked to be a
    ``base`` when it is built). The error names the key and the value."""
    target = node.get("_target_")
    if not isinstance(target, str):
        raise ValueError(f"{where}._target_ must name a class, got {target!r}")
    try:
        obj = get_method(target)
    except Exception as err:  # noqa: BLE001 - hydra raises ImportError or ValueError; the message is what matters
        raise ValueError(f"{where}._target_={target!r} cannot be imported: {err}") from None
    if isinstance(obj, type) and issubclass(obj, base) or not isinstance(obj, type) and callable(obj):
        return obj
    raise ValueError(f"{where}._target_={target!r} is not a {base.__module__}.{base.__qualname__}")


def _build(where: str, node: dict, base: type, **extra):
    try:
        built = _class(where, node, base)(**extra, **_kwargs(node))
    except TypeError as err:
        raise ValueError(f"{where}: {err}") from None
    if not isinstance(built, base):
        raise ValueError(f"{where}._target_={node['_target_']!r} built a {type(built).__name__}, not a {base.__name__}")
    return built


def _kwargs(node: dict) -> dict:
    return {k: v for k, v in node.items() if k != "_target_"}


def _collector_class(cfg: DictConfig) -> type:
    cls = _class("collector", _node(cfg, "collector", DEFAULT_COLLECTOR), BaseCollector)
    if not isinstance(cls, type):
        raise ValueError(f"collector._target_={cfg.collector._target_!r} must name a collector class")
    return cls


def collects_in_workers(cfg: DictConfig) -> bool:
    """True when the ``collector`` entry steps envs in worker processes of its own."""
    return issubclass(_collector_class(cfg), _MultiCollector)


def make_training_env(cfg: DictConfig, seed: int, device):
    """The run's training env: ``make_env`` of ``cfg.env`` with the ``transform`` entries that apply to training
    (the in-process collector's, or one collector worker's)."""
    from ..envs import make_env

    env = make_env(cfg.env.id, seed=seed, num_envs=cfg.env.num_envs, device=device, backend=cfg.env.backend)
    return training_transforms(cfg, env)


def worker_env_factory(cfg: DictConfig, device):
    """``factory(seed) -> env``: a collector worker's training env (:func:`make_training_env`; a top-level
    function of picklable arguments: it is sent to the worker processes)."""
    return functools.partial(_worker_env, OmegaConf.to_container(cfg, resolve=True), str(device))


def _worker_env(cfg: dict, device: str, seed: int):
    return make_training_env(OmegaConf.create(cfg), seed, device)


def check_components(cfg: DictConfig, algorithm: str | None) -> None:
    """Refuse a collector, replay buffer or transform entry that names no class of the right kind, or whose
    arguments are out of range (called by :func:`~hcrl_torchrl.training.check_config`)."""
    cls = _collector_class(cfg)
    node = _node(cfg, "collector", DEFAULT_COLLECTOR)
    if issubclass(cls, _MultiCollector):
        check_number("collector.num_workers", node.get("num_workers"), low=1, integer=True, type_error=ValueError)
        stateful = [name for name, t in _transform_nodes(cfg) if hasattr(_class(name, t, Transform), "freeze")]
        if stateful:
            raise ValueError(f"transform {stateful} keeps statistics in the env, which a {cls.__name__}'s workers "
                             f"would each keep apart; use collector=sync with it")
    for name, t in _transform_nodes(cfg):
        _class(f"transform.{name}", t, Transform)
    if algorithm == "dsac":
        rb = _replay_buffer_node(cfg)
        _class("replay_buffer", rb, ReplayBuffer)
        _class("replay_buffer.storage", rb["storage"], Storage)
        _class("replay_buffer.sampler", rb["sampler"], Sampler)
        check_number("replay_buffer.storage.max_size", rb["storage"].get("max_size"), low=1, integer=True,
                     type_error=ValueError)
        check_number("replay_buffer.batch_size", rb.get("batch_size"), low=1, integer=True, type_error=ValueError)


def _transform_nodes(cfg: DictConfig) -> list[tuple[str, dict]]:
    node = cfg.get("transform")
    if node is None:
        return []
    if not isinstance(node, DictConfig):
        raise ValueError(f"transform must be chosen from its group (transform=[vec_norm_v2,reward_scaling]), "
                         f"got {node!r}")
    return [(str(name), OmegaConf.to_container(t, resolve=True)) for name, t in node.items()]


def _reward_only(transform: Transform, reward_keys=("reward",)) -> bool:
    """A transform that reads only rewards changes what the agent learns from, not what the policy sees: the
    training env's alone (the reported TAR is ``episode_reward``, summed before any transform)."""
    keys = list(getattr(transform, "in_keys", None) or [])
    return bool(keys) and all((k[-1] if isinstance(k, tuple) else k) in reward_keys for k in keys)


def _append(env, transforms: list[Transform]):
    if not transforms:
        return env
    env = TransformedEnv(env)
    for t in transforms:
        env.append_transform(t)
    return env


def training_transforms(cfg: DictConfig, env):
    """``env`` with the ``transform`` entries appended in order (``env`` itself when none is chosen)."""
    return _append(env, [_build(f"transform.{name}", node, Transform) for name, node in _transform_nodes(cfg)])


def eval_transforms(cfg: DictConfig, env, eval_env):
    """``eval_env`` with the entries that change what the policy sees (not reward-only ones, see
    :func:`_reward_only`), a stateful one (VecNormV2) as a frozen copy that :func:`sync_eval_transforms` feeds
    with the training env's statistics."""
    kept = []
    for name, node in _transform_nodes(cfg):
        transform = _build(f"transform.{name}", node, Transform)
        if not _reward_only(transform):
            if hasattr(transform, "freeze"):
                transform.freeze()
            kept.append(transform)
    return _append(eval_env, kept)


def build_transforms(cfg: DictConfig, env, eval_env):
    """(training env, evaluation env) with their transforms (:func:`training_transforms`,
    :func:`eval_transforms`)."""
    return training_transforms(cfg, env), eval_transforms(cfg, env, eval_env)


def sync_eval_transforms(env, eval_env) -> None:
    """The evaluation env's stateful transforms take the training env's current statistics (before each
    evaluation): the policy is judged on the observations it was trained on."""
    if not isinstance(env, TransformedEnv) or not isinstance(eval_env, TransformedEnv):
        return
    by_class = {}
    for t in env.transform:
        by_class.setdefault(type(t), []).append(t)
    for t in eval_env.transform:
        if hasattr(t, "freeze") and by_class.get(type(t)):
            t.load_state_dict(by_class[type(t)].pop(0).state_dict())


def make_collector(cfg: DictConfig, env, policy, frames_left: int, device, init_random_frames: int = 0,
                   env_factory=None):
    """The ``collector`` entry's TorchRL collector for the frames still to collect (random actions for the
    first ``init_random_frames``); ``cfg`` without a collector entry gets TorchRL's ``Collector``.

    In-process (``Collector``): steps ``env``. Multi-process: ``num_workers`` envs from
    ``env_factory(seed)``, worker i seeded :func:`worker_seed`, policy weights sent with
    ``update_policy_weights_()`` (atomic shared-memory scheme: a worker never reads half-updated weights).
    No ``("collector", "traj_ids")``: nothing here reads them (GAE and the episode totals use the done flags), and a
    resumed run's collector would number its trajectories from 0 again. No policy transforms appended: the
    agents' policies are feed-forward."""
    cls = _collector_class(cfg)
    kwargs = _kwargs(_node(cfg, "collector", DEFAULT_COLLECTOR))
    common = dict(frames_per_batch=cfg.frames_per_batch, total_frames=max(frames_left, 1), device=device,
                  init_random_frames=init_random_frames or None, auto_register_policy_transforms=False)
    if not issubclass(cls, _MultiCollector):
        return cls(env, policy, track_traj_ids=False, **common, **kwargs)
    if env_factory is None:
        raise ValueError(f"collector={cls.__name__} builds an env in each worker: pass env_factory")
    from torchrl.weight_update import SharedMemWeightSyncScheme

    workers = kwargs.pop("num_workers")
    kwargs.setdefault("weight_sync_schemes", {"policy": SharedMemWeightSyncScheme(atomic=True)})
    kwargs.setdefault("num_threads", torch.get_num_threads())
    factories = [functools.partial(env_factory, worker_seed(cfg.seed, i)) for i in range(workers)]
    return cls(factories, policy, **common, **kwargs)


def _replay_buffer_node(cfg: DictConfig) -> dict:
    rb = _node(cfg, "replay_buffer", _REPLAY_BUFFER)
    rb.setdefault("_target_", _REPLAY_BUFFER["_target_"])
    rb.setdefault("storage", dict(_REPLAY_BUFFER["storage"]))
    rb.setdefault("sampler", dict(_REPLAY_BUFFER["sampler"]))
    return rb


def make_replay_buffer(cfg: DictConfig, device) -> ReplayBuffer:
    """The ``replay_buffer`` entry with its ``storage`` and ``sampler`` (a LazyTensorStorage with ``device: null``
    lives on the run's device)."""
    rb = _replay_buffer_node(cfg)
    storage_node, sampler_node = rb.pop("storage"), rb.pop("sampler")
    storage_cls = _class("replay_buffer.storage", storage_node, Storage)
    in_memory = (isinstance(storage_cls, type) and issubclass(storage_cls, LazyTensorStorage)
                 and not issubclass(storage_cls, LazyMemmapStorage))
    if in_memory and storage_node.get("device") is None:
        storage_node["device"] = device
    storage = _build("replay_buffer.storage", storage_node, Storage)
    sampler = _build("replay_buffer.sampler", sampler_node, Sampler)
    return _build("replay_buffer", rb, ReplayBuffer, storage=storage, sampler=sampler)


def is_prioritized(replay_buffer: ReplayBuffer) -> bool:
    """Whether the buffer's sampler draws by priority (the agent then feeds it the critics' TD errors)."""
    return isinstance(replay_buffer.sampler, (PrioritizedSampler, TensorPrioritizedSampler))

