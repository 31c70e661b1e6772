"""``BatchedGymnasiumEnv``: a TorchRL env that steps one or many Gymnasium envs ("worlds") itself.

TorchRL's GymWrapper with an info reader and a RewardSum transform costs several hundred microseconds per
step in conversions, spec checks and transforms: more than the physics of most of our robots. This env
writes every world's observation, reward, cost, selected info entries and flags, and the episode totals,
into preallocated numpy buffers, and hands them to TorchRL as views of one tensor per step, so the TorchRL
overhead is paid once per batch and is small even for one world. Both task families use it: the
navigation tasks (cost from ``info["cost"]``) and the velocity tasks (cost from the info velocities).

``world_state()`` / ``load_world_state()`` snapshot and restore everything the envs' future depends on
(MuJoCo data, RNGs, episode counters and totals), so that a resumed training run continues its episodes
instead of restarting them.
"""

from __future__ import annotations

import warnings
from typing import Callable, Sequence

import gymnasium as gym
import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..fastpath import UpstreamPin, decide
from ..state import generator_state, mujoco_state, set_generator_state, set_mujoco_state
from ..validation import check_number

__all__ = ["BatchedGymnasiumEnv", "ENVBASE_STEP_PIN", "WorldsEnv", "load_world", "snapshot_world"]

#: the EnvBase code BatchedGymnasiumEnv's one-pass step re-implements (step_and_maybe_reset, step, maybe_reset) or skips
#: (the step output's processing, which its buffers make redundant)
ENVBASE_STEP_PIN = UpstreamPin("TorchRL's EnvBase._step_and_maybe_reset, step, maybe_reset and _step_proc_data",
                               lambda: [EnvBase._step_and_maybe_reset, EnvBase.step, EnvBase.maybe_reset,
                                        EnvBase._step_proc_data], {"cdb3c2a455003c42"}, "torchrl 0.15.0")

_PLAIN = (bool, int, float, str)


def snapshot_world(world: gym.Env) -> dict:
    """The state of one Gymnasium MuJoCo env as tensors and plain values: its wrappers' counters, the MuJoCo
    data, its ``np_random`` and, when the unwrapped env has ``get_state()``, what that returns (for envs with
    state of their own, e.g. a layout RNG)."""
    wrappers, env = [], world
    while isinstance(env, gym.Wrapper):
        # counters and flags (TimeLimit's step count, OrderEnforcing's and the env checker's flags)
        wrappers.append(_plain_fields(env))
        env = env.env
    if not (isinstance(getattr(env, "model", None), mujoco.MjModel) and isinstance(getattr(env, "data", None),
                                                                                 mujoco.MjData)):
        raise TypeError(f"cannot snapshot a world of type {type(env).__name__}: it has no MuJoCo model and data")
    return {"env": type(env).__name__, "wrappers": wrappers, "mujoco": mujoco_state(env.model, env.data),
            "np_random": generator_state(env._np_random), "np_random_seed": env._np_random_seed,
            "own": env.get_state() if hasattr(env, "get_state") else None}


def _plain_fields(wrapper: gym.Wrapper) -> dict:
    return {k: v for k, v in vars(wrapper).items() if isinstance(v, _PLAIN)}


def load_world(world: gym.Env, state: dict) -> None:
    """Restore a :func:`snapshot_world` into a world built the same way. Each wrapper takes the counters of
    the next saved wrapper that has all of its fields (a counter still unset, e.g. a TimeLimit's step count
    before the first reset, is not a field yet), so a snapshot taken with more wrappers (an earlier
    version built the velocity worlds with ``gym.make``'s call checkers too) loads into the leaner chain; a
    wrapper with no saved counterpart is refused."""
    wrappers, env = [], world
    while isinstance(env, gym.Wrapper):
        wrappers.append(env)
        env = env.env
    saved = list(state["wrappers"])
    matched = []
    for wrapper in wrappers:
        fields = set(_plain_fields(wrapper))
        index = next((i for i, values in enumerate(saved) if fields <= set(values)), None)
        if index is None:
            break
        matched.append(saved[index])
        saved = saved[index + 1:]
    if state["env"] != type(env).__name__ or len(matched) != len(wrappers):
        raise ValueError(f"a snapshot of a {state['env']} world with {len(state['wrappers'])} wrappers does not fit "
                         f"this {type(env).__name__} world with {len(wrappers)} ({[type(w).__name__ for w in wrappers]})")
    for wrapper, values in zip(wrappers, matched):
        for key, value in values.items():
            setattr(wrapper, key, value)
    set_mujoco_state(env.model, env.data, state["mujoco"])
    if state["np_random"] is None:
        env._np_random = None
    else:
        env.np_random  # noqa: B018 -- creates the generator the state is written into
        set_generator_state(env._np_random, state["np_random"])
    env._np_random_seed = state["np_random_seed"]
    if state["own"] is not None:
        env.set_state(state["own"])


def _renamed(old: str, old_value, new: str, new_value):
    """``new_value``, or the value passed under the deprecated name ``old`` (with a DeprecationWarning)."""
    if old_value is None:
        return new_value
    if new_value is not None:
        raise TypeError(f"pass {new} or its deprecated name {old}, not both")
    warnings.warn(f"{old}= is deprecated: the argument is {new}=", DeprecationWarning, stacklevel=3)
    return old_value


class BatchedGymnasiumEnv(EnvBase):
    """``num_envs`` Gymnasium envs ("worlds") ``create_env_fn()`` (flat Box observation and Box action) stepped
    in this process as one TorchRL env;
    batch size ``[]`` for one world, else ``[num_envs]``.

    Keys: ``observation`` (float32), ``reward`` and ``cost`` (float32 ``[..., 1]``, both in the reward spec;
    the cost is ``cost(info)`` of each step), ``done`` / ``terminated`` / ``truncated``, the episode totals
    ``episode_reward`` and ``episode_cost`` (kept here, as TorchRL's RewardSum would, at a fraction of a
    transform's cost), and each of ``info_keys`` as a float32 ``[..., 1]`` observation entry (0 after a
    reset). ``set_seed(s)`` seeds world i's next reset with ``s + i`` (the first episode is not lost to an
    immediate reset); partial resets (``"_reset"``) reset only the flagged worlds. ``lean_step(world)``, when
    given, may return a function that computes ``world.step`` with less overhead (e.g.
    :func:`~hcrl_torchrl.envs.lean_step.lean_step`); where it returns None, ``world.step`` is called.
    ``make_world`` and ``step_of`` are the deprecated (0.1) names of ``create_env_fn`` and ``lean_step``.
    """

    def __init__(self, create_env_fn: Callable[[], gym.Env] | None = None, *, cost: Callable[[dict], float],
                 info_keys: Sequence[str] = (), num_envs: int = 1, device="cpu",
                 lean_step: Callable[[gym.Env], Callable | None] | None = None,
                 make_world: Callable[[], gym.Env] | None = None,
                 step_of: Callable[[gym.Env], Callable | None] | None = None) -> None:
        create_env_fn = _renamed("make_world", make_world, "create_env_fn", create_env_fn)
        lean_step = _renamed("step_of", step_of, "lean_step", lean_step)
        if not callable(create_env_fn):
            raise TypeError(f"create_env_fn must be a function returning a Gymnasium env, got "
                            f"{type(create_env_fn).__name__}")
        check_number("num_envs", num_envs, low=1, integer=True, type_error=ValueError)
        if lean_step is not None and not callable(lean_step):
            raise TypeError(f"lean_step must be a function of a world, got {type(lean_step).__name__}")
        batch = torch.Size([]) if num_envs == 1 else torch.Size([num_envs])
        super().__init__(device=device, batch_size=batch)
        # the one-pass step and the skipped output processing: while EnvBase is the code they mirror
        self.one_pass_step = decide("BatchedGymnasiumEnv one-pass step_and_maybe_reset", ENVBASE_STEP_PIN.mismatch)
        self.worlds = [create_env_fn() for _ in range(num_envs)]
        # each world's step: ``lean_step(world)`` where it gives one (an equal, leaner step), else world.step
        self._world_steps = [(lean_step(world) if lean_step is not None else None) or world.step
                             for world in self.worlds]
        first = self.worlds[0]
        if len(first.observation_space.shape) != 1 or len(first.action_space.shape) != 1:
            raise ValueError(f"worlds need flat Box observation and action spaces, got {first.observation_space} "
                             f"and {first.action_space}")
        self._cost_of, self._info_keys = cost, tuple(info_keys)
        obs_dim, act_dim = first.observation_space.shape[0], first.action_space.shape[0]
        # one float buffer per step: [observation, reward, cost, episode_reward, episode_cost, info...],
        # converted to torch in one copy and handed out as views; one for the flags [done, terminated, truncated]
        self._obs_dim = obs_dim
        self._split_sizes = [obs_dim, 1, 1, 1, 1, *[1] * len(self._info_keys)]
        self._values = np.zeros((num_envs, obs_dim + 4 + len(self._info_keys)))
        self._obs = self._values[:, :obs_dim]
        self._signals = self._values[:, obs_dim:obs_dim + 4]
        self._info = self._values[:, obs_dim + 4:]
        self._flags = np.zeros((num_envs, 3), dtype=bool)
        self._seeds: list[int | None] = [None] * num_envs
        self._started = np.zeros(num_envs, dtype=bool)  # world i has been reset at least once
        self._continue = False  # set by load_world_state: the next reset continues the restored episodes
        self._squeeze = num_envs == 1
        column = lambda: Unbounded((*batch, 1), device=self.device)  # noqa: E731
        self.observation_spec = Composite(observation=Unbounded((*batch, obs_dim), device=self.device),
                                          episode_reward=column(), episode_cost=column(),
                                          **{k: column() for k in self._info_keys}, shape=batch)
        low = torch.as_tensor(first.action_space.low, dtype=torch.float32, device=self.device)
        high = torch.as_tensor(first.action_space.high, dtype=torch.float32, device=self.device)
        self.action_spec = Bounded(low.expand(*batch, act_dim), high.expand(*batch, act_dim), (*batch, act_dim),
                                   device=self.device)
        self.reward_spec = Composite(reward=column(), cost=column(), shape=batch)
        flag = Categorical(2, (*batch, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=batch)

    def _output(self, with_reward: bool) -> TensorDictBase:
        values, flags = (self._values[0], self._flags[0]) if self._squeeze else (self._values, self._flags)
        values = torch.from_numpy(values).to(torch.float32)  # a copy: the buffers are reused next step
        flags = torch.from_numpy(flags.copy())
        if self.device.type != "cpu":
            values, flags = values.to(self.device, non_blocking=True), flags.to(self.device, non_blocking=True)
        # views of the two copies, cut in one call each
        observation, reward, cost, episode_reward, episode_cost, *info = values.split_with_sizes(self._split_sizes, -1)
        done, terminated, truncated = flags.split_with_sizes([1, 1, 1], -1)
        out = {"observation": observation, "done": done, "terminated": terminated, "truncated": truncated,
               "episode_reward": episode_reward, "episode_cost": episode_cost, **dict(zip(self._info_keys, info))}
        if with_reward:
            out["reward"], out["cost"] = reward, cost
        return TensorDict._new_unsafe(out, self.batch_size, device=self.device)

    def _step_proc_data(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        """``_output`` writes every reward and done key of the specs in their shapes and dtypes, which is
        what EnvBase's processing of a step's output checks and completes; with ``run_type_checks`` set
        it runs all the same."""
        if self.run_type_checks or not self.one_pass_step:
            return super()._step_proc_data(next_tensordict)
        return next_tensordict

    def _step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """EnvBase's ``step_and_maybe_reset`` without ``step``'s per-call bookkeeping and ``maybe_reset``'s done
        reduction, for what collectors send: a plain TensorDict of the env's batch size and device, with no
        partial-step mask or preset ``"next"``. The step's output goes to ``"next"``, EnvBase's own ``step_mdp``
        makes the next root, and the worlds whose episode ended (read from the flags buffer) are reset through
        EnvBase's ``maybe_reset``. Anything else (and ``run_type_checks``) takes EnvBase's whole path; both give
        the same data (tests/test_envs.py)."""
        if (self.run_type_checks or not self.one_pass_step or type(tensordict) is not TensorDict or tensordict.device != self.device
                or tensordict.batch_size != self.batch_size or self._post_step_mdp_hooks is not None
                or self.__dict__.get("_torchrl_native_autoreset", False)
                or "_step" in tensordict.keys() or "next" in tensordict.keys()):
            return super()._step_and_maybe_reset(tensordict)
        tensordict.set("next", self._step(tensordict))
        root = self._step_mdp(tensordict)
        if self._flags[:, 0].any():
            root = self.maybe_reset(root)
        return tensordict, root

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1).cpu().numpy()
        resume, self._continue = self._continue, False
        for i, world in enumerate(self.worlds):
            if mask is not None and not mask[i]:
                continue
            if resume and self._started[i] and not self._flags[i, 0]:
                continue  # a restored episode goes on from where it was
            self._started[i] = True
            obs, _ = world.reset(seed=self._seeds[i])
            self._seeds[i] = None
            self._obs[i] = obs
            self._flags[i] = False
            self._signals[i] = 0.0
            self._info[i] = 0.0
        return self._output(with_reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach()
        actions = (actions if actions.device.type == "cpu" else actions.cpu()).numpy().reshape(len(self.worlds), -1)
        signals, cost_of, info_keys = self._signals, self._cost_of, self._info_keys
        for i, step in enumerate(self._world_steps):
            obs, reward, terminated, truncated, info = step(actions[i])
            self._obs[i] = obs
            cost = cost_of(info)
            signals[i] = reward, cost, signals[i, 2] + reward, signals[i, 3] + cost
            if info_keys:
                self._info[i] = [info[k] for k in info_keys]
            self._flags[i] = terminated or truncated, terminated, truncated
        return self._output(with_reward=True)

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """Uniform random actions in the box, drawn with torch's generator (TorchRL's generic spec sampler
        costs more than a Point physics step)."""
        if tensordict is None:
            tensordict = TensorDict(batch_size=self.batch_size, device=self.device)
        spec = self.action_spec
        u = torch.rand(spec.shape, device=self.device)
        tensordict.set("action", spec.space.low + u * (spec.space.high - spec.space.low))
        return tensordict

    def world_state(self) -> dict:
        """Everything the env's future depends on, as tensors and plain values (``torch.save`` it and read
        it back with ``weights_only=True``): each world's :func:`snapshot_world`, the pending seeds, and the
        current observation, flags and episode totals."""
        return {"values": torch.from_numpy(self._values.copy()), "flags": torch.from_numpy(self._flags.copy()),
                "started": torch.from_numpy(self._started.copy()), "seeds": list(self._seeds),
                "worlds": [snapshot_world(world) for world in self.worlds]}

    def load_world_state(self, state: dict) -> None:
        """Restore a :meth:`world_state` into an env built the same way (same task and ``num_envs``). The next
        ``reset()`` continues every episode that was under way and resets only the worlds whose episode had
        ended, so a collector built afterwards picks up the restored episodes where they were."""
        if len(state["worlds"]) != len(self.worlds) or tuple(state["values"].shape) != self._values.shape:
            raise ValueError(f"a world state of {len(state['worlds'])} worlds with {tuple(state['values'].shape)} "
                             f"values does not fit this env ({len(self.worlds)} worlds, {self._values.shape})")
        for world, world_state in zip(self.worlds, state["worlds"]):
            load_world(world, world_state)
        self._values[...] = state["values"].numpy()
        self._flags[...] = state["flags"].numpy()
        self._started[...] = state["started"].numpy()
        self._seeds = list(state["seeds"])
        self._continue = True

    def _set_seed(self, seed: int | None) -> None:
        self._seeds = [None if seed is None else seed + i for i in range(len(self.worlds))]

    def render(self, index: int = 0) -> np.ndarray | None:
        """The frame of world ``index`` (needs ``render_mode="rgb_array"``)."""
        return self.worlds[index].render()

    def close(self, *, raise_if_closed: bool = True) -> None:
        for world in self.worlds:
            world.close()
        super().close(raise_if_closed=raise_if_closed)


class WorldsEnv(BatchedGymnasiumEnv):
    """Deprecated (0.1 name) of :class:`BatchedGymnasiumEnv`."""

    def __init__(self, *args, **kwargs) -> None:
        warnings.warn("WorldsEnv is deprecated: it is BatchedGymnasiumEnv now", DeprecationWarning, stacklevel=2)
        super().__init__(*args, **kwargs)
