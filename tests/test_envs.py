"""Cost-aware velocity tasks: reproducibility against the original Safety-Gymnasium, specs, batching."""

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from hcrl_torchrl.envs import VELOCITY_TASKS, available_envs, make_env, safety_gymnasium_available
from hcrl_torchrl.envs.safety_gymnasium import wrap_safety_gymnasium

pytestmark = [pytest.mark.filterwarnings("ignore::DeprecationWarning"), pytest.mark.filterwarnings("ignore::UserWarning")]

REFERENCE = json.loads((Path(__file__).parent / "data" / "safety_gymnasium_velocity.json").read_text())

# How many steps of each task reproduce the original (Safety-Gymnasium 1.0.0 on MuJoCo 2.3.3) to 1e-4, see
# docs/envs.md: Swimmer, HalfCheetah and Walker2d every recorded step; Hopper, Ant and Humanoid until their
# first ground contact, after which MuJoCo >= 3's contact solver gives different trajectories. The first
# observation matches for every task.
EXACT_STEPS = {"SafetySwimmerVelocity-v1": None, "SafetyHalfCheetahVelocity-v1": None,
               "SafetyWalker2dVelocity-v1": None, "SafetyHopperVelocity-v1": 9,
               "SafetyAntVelocity-v1": 1, "SafetyHumanoidVelocity-v1": 8}


def test_registry_lists_the_six_velocity_tasks():
    assert set(VELOCITY_TASKS) <= set(available_envs())
    assert len(VELOCITY_TASKS) == 6


@pytest.mark.parametrize("traj", REFERENCE["trajectories"], ids=lambda t: f"{t['env_id']}-{t['seed']}")
def test_reproduces_the_original(traj):
    env_id = traj["env_id"]
    env = make_env(env_id, seed=traj["seed"], backend="native")
    obs = env.reset()["observation"].double().numpy()
    ref = np.asarray(traj["first_observation"])
    np.testing.assert_allclose(obs, ref, atol=1e-6)
    steps = len(traj["action"]) if EXACT_STEPS[env_id] is None else EXACT_STEPS[env_id]
    env = make_env(env_id, seed=traj["seed"], backend="native")  # a fresh env: the seed applies to its first reset
    td = env.reset()
    for k in range(steps):
        td["action"] = torch.tensor(traj["action"][k])
        td = env.step(td)
        nxt = td["next"]
        assert float(nxt["reward"]) == pytest.approx(traj["reward"][k], abs=1e-4), k
        assert float(nxt["cost"]) == traj["cost"][k], k
        assert bool(nxt["terminated"]) == traj["terminated"][k], k
        np.testing.assert_allclose(nxt["observation"].double().numpy(), traj["observation"][k], atol=1e-4)
        td = env.step_mdp(td)


def test_reference_exercises_the_cost():
    assert sum(sum(t["cost"]) for t in REFERENCE["trajectories"] if EXACT_STEPS[t["env_id"]] is None) >= 10


@pytest.mark.parametrize("env_id", sorted(VELOCITY_TASKS))
def test_specs_keys_and_cost_rule(env_id):
    task = VELOCITY_TASKS[env_id]
    env = make_env(env_id, seed=1)
    check_env_specs(env)
    assert env.observation_spec["observation"].shape == (task.obs_dim,)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.reward_spec["cost"].shape == (1,) and env.reward_spec["cost"].dtype == torch.float32
    rollout = env.rollout(30)
    nxt = rollout["next"]
    speed = nxt["x_velocity"] if not task.planar else torch.hypot(nxt["x_velocity"], nxt["y_velocity"])
    torch.testing.assert_close(nxt["cost"], (speed > task.threshold).float())
    torch.testing.assert_close(nxt["episode_cost"][-1, 0], nxt["cost"].sum())
    torch.testing.assert_close(nxt["episode_reward"][-1, 0], nxt["reward"].sum())


def test_cost_fires_above_the_threshold():
    """Drive HalfCheetah's x-velocity above 3.2096 by setting the state: the cost must switch on."""
    env = make_env("SafetyHalfCheetahVelocity-v1", seed=0)
    td = env.reset()
    sim = env.worlds[0].unwrapped
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    qvel[0] = 8.0  # root x-velocity
    sim.set_state(qpos, qvel)
    td = env.rand_step(td)
    assert float(td["next", "x_velocity"]) > 3.2096
    assert float(td["next", "cost"]) == 1.0


def test_vector_env_seeds_resets_and_specs():
    env = make_env("SafetyHopperVelocity-v1", seed=3, num_envs=4)
    first = env.reset()["observation"]
    for i in range(4):  # sub-env i starts where a single env seeded seed + i does
        torch.testing.assert_close(first[i], make_env("SafetyHopperVelocity-v1", seed=3 + i).reset()["observation"])
    rollout = env.rollout(120, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    assert done.any()  # Hopper falls within 120 random steps
    i, t = done.nonzero()[0].tolist()
    assert float(rollout["next", "episode_reward"][i, t + 1]) == pytest.approx(float(rollout["next", "reward"][i, t + 1]))
    check_env_specs(env)


@pytest.mark.parametrize("num_envs", [1, 3])
def test_worlds_env_skips_step_processing_that_would_change_nothing(num_envs):
    """BatchedGymnasiumEnv skips EnvBase's per-step reward-shape / done-completion pass: on its step outputs that pass
    changes nothing (same keys, shapes, dtypes and values), and with run_type_checks set it still runs."""
    from torchrl.envs import EnvBase
    from torchrl.envs.utils import step_mdp

    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)
    td, ended = env.reset(), 0
    for _ in range(120):
        td["action"] = env.action_spec.rand()
        out = env._step(td)
        ended += int(out["done"].sum())
        processed = EnvBase._step_proc_data(env, out.clone())
        assert env._step_proc_data(out) is out
        assert set(processed.keys(True)) == set(out.keys(True))
        for key in processed.keys(True, True):
            assert processed[key].dtype == out[key].dtype and torch.equal(processed[key], out[key]), key
        td = env.maybe_reset(step_mdp(td.set("next", out)))
    assert ended  # episodes ended (Hopper falls within 120 random steps) and were reset on the way
    env.run_type_checks = True
    with pytest.raises(TypeError, match="reward.dtype"):
        env._step_proc_data(out.set("reward", out["reward"].double()))


@pytest.mark.parametrize("num_envs", [1, 3])
def test_worlds_env_step_and_maybe_reset_equals_envbase(num_envs, monkeypatch):
    """BatchedGymnasiumEnv's one-pass step_and_maybe_reset against EnvBase's step + step_mdp + maybe_reset, in TorchRL's
    Collector with the training scripts' sampler: the same batches, key for key and bit for bit, over episodes
    that end and reset (partially, for several worlds); with run_type_checks EnvBase's path runs."""
    from torchrl.collectors import Collector
    from torchrl.envs import EnvBase

    from hcrl_torchrl.envs.worlds import BatchedGymnasiumEnv
    from hcrl_torchrl.modules import TanhNormalSampler, make_ppo_models

    torch.manual_seed(0)  # the same actor whatever ran before
    actor = make_ppo_models(11, 3, num_cells=(16,))[0]

    def batches():
        torch.manual_seed(0)
        env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)
        collector = Collector(env, TanhNormalSampler(actor), frames_per_batch=200 * num_envs,
                              total_frames=600 * num_envs, device="cpu", auto_register_policy_transforms=False)
        out = [batch.clone() for batch in collector]
        collector.shutdown()
        return out

    def steps():  # the two tensordicts step_and_maybe_reset returns, step by step
        torch.manual_seed(0)
        env, sampler, out = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs), TanhNormalSampler(actor), []
        root = env.reset()
        for _ in range(300):
            data, root = env.step_and_maybe_reset(sampler(root))
            out += [data.clone(), root.clone()]
        return out

    lean, lean_steps = batches(), steps()
    calls = []
    generic = EnvBase._step_and_maybe_reset
    monkeypatch.setattr(BatchedGymnasiumEnv, "_step_and_maybe_reset", lambda self, td: calls.append(1) or generic(self, td))
    reference, reference_steps = batches(), steps()
    assert len(calls) == 900
    assert sum(int(b["next", "done"].sum()) for b in lean) >= 3  # episodes ended and were reset
    assert sum(int(td["next", "done"].sum()) for td in lean_steps[::2]) >= 3
    for got, expected in zip(lean + lean_steps, reference + reference_steps):
        assert set(got.keys(True, True)) == set(expected.keys(True, True))
        for key in expected.keys(True, True):
            assert got[key].dtype == expected[key].dtype and torch.equal(got[key], expected[key]), key
    monkeypatch.undo()
    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)
    env.run_type_checks = True
    seen = []
    monkeypatch.setattr(EnvBase, "_step_and_maybe_reset", lambda self, td: seen.append(1) or generic(self, td))
    env.step_and_maybe_reset(env.rand_action(env.reset()))
    assert seen == [1]


def test_batched_serial_env_and_collector():
    from torchrl.collectors import Collector

    env = make_env("SafetyHopperVelocity-v1", seed=3, num_envs=3, vectorize="serial")
    first = env.reset()["observation"]  # the seeded reset: sub-env 0 gets the seed itself
    assert first.shape == (3, 11) and not torch.allclose(first[0], first[1])
    torch.testing.assert_close(first[0], make_env("SafetyHopperVelocity-v1", seed=3).reset()["observation"])
    check_env_specs(env)
    collector = Collector(env, policy=None, frames_per_batch=30, total_frames=60)
    for batch in collector:
        assert ("next", "cost") in batch.keys(True) and batch["next", "cost"].shape[-1] == 1
    collector.shutdown()


def test_parallel_env():
    env = make_env("SafetySwimmerVelocity-v1", seed=0, num_envs=2, vectorize="parallel")
    try:
        rollout = env.rollout(5)
        assert rollout["next", "cost"].shape == (2, 5, 1)
    finally:
        env.close()


def test_bad_input():
    with pytest.raises(ValueError, match="unknown env id 'SafetyCatVelocity-v1'; available: .*SafetyAntVelocity-v1"):
        make_env("SafetyCatVelocity-v1")
    with pytest.raises(ValueError, match="backend must be one of"):
        make_env("SafetyAntVelocity-v1", backend="isaac")
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got 0"):
        make_env("SafetyAntVelocity-v1", num_envs=0)
    with pytest.raises(ValueError, match="device must be 'auto' or a torch device string"):
        make_env("SafetyAntVelocity-v1", device="gpu0")


@pytest.mark.skipif(safety_gymnasium_available(), reason="the original package imports here")
def test_missing_original_backend_says_how_to_install():
    with pytest.raises(ImportError, match=r"pip install .*safety-gymnasium==1.0.0"):
        make_env("SafetyHopperVelocity-v1", backend="safety-gymnasium")


class FakeSafetyEnv(gym.Env):
    """A 6-tuple env like Safety-Gymnasium's: cost 1 whenever the action's first entry is positive."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=3), {}

    def step(self, action):
        self.t += 1
        cost = float(action[0] > 0)
        return self.np_random.normal(size=3), float(action.sum()), cost, False, self.t >= 5, {}


def test_safety_gymnasium_adapter_normalises_cost():
    env = wrap_safety_gymnasium(FakeSafetyEnv(), seed=0)
    check_env_specs(env)
    assert "cost" not in env.observation_spec.keys()
    assert env.reward_spec["cost"].shape == (1,) and env.reward_spec["cost"].dtype == torch.float32
    rollout = env.rollout(5)
    torch.testing.assert_close(rollout["next", "cost"], (rollout["action"][:, :1] > 0).float())
    torch.testing.assert_close(rollout["next", "episode_cost"][-1], rollout["next", "cost"].sum(0))


@pytest.mark.skipif(not safety_gymnasium_available(), reason="safety_gymnasium does not import on this Python")
def test_real_safety_gymnasium_backend_matches_native():
    real = make_env("SafetyHalfCheetahVelocity-v1", seed=0, backend="safety-gymnasium")
    native = make_env("SafetyHalfCheetahVelocity-v1", seed=0, backend="native")
    torch.testing.assert_close(real.reset()["observation"], native.reset()["observation"], atol=1e-6, rtol=0)
    assert math.isfinite(float(real.rollout(3)["next", "cost"].sum()))


def test_batched_gymnasium_env_rejects_non_box_worlds_and_bad_sizes():
    import gymnasium as gym

    from hcrl_torchrl.envs import BatchedGymnasiumEnv

    with pytest.raises(ValueError, match="flat Box observation and action spaces"):
        BatchedGymnasiumEnv(lambda: gym.make("CartPole-v1"), cost=lambda info: 0.0)  # Discrete actions
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got 2.5"):
        BatchedGymnasiumEnv(lambda: gym.make("Pendulum-v1"), cost=lambda info: 0.0, num_envs=2.5)
    with pytest.raises(TypeError, match="lean_step must be a function of a world, got str"):
        BatchedGymnasiumEnv(lambda: gym.make("Pendulum-v1"), cost=lambda info: 0.0, lean_step="lean")
    with pytest.raises(TypeError, match="create_env_fn must be a function returning a Gymnasium env, got str"):
        BatchedGymnasiumEnv("Pendulum-v1", cost=lambda info: 0.0)
    env = BatchedGymnasiumEnv(lambda: gym.make("Pendulum-v1"), cost=lambda info: 0.5, num_envs=2)
    env.set_seed(0)
    td = env.rollout(4)
    torch.testing.assert_close(td["next", "cost"], torch.full((2, 4, 1), 0.5))
    torch.testing.assert_close(td["next", "episode_cost"][:, -1], torch.full((2, 1), 2.0))


def test_the_0_1_env_names_still_build_the_same_env():
    """WorldsEnv(make_world=..., step_of=...) is BatchedGymnasiumEnv(create_env_fn=..., lean_step=...), with a
    DeprecationWarning per old name, and rolls out the same steps; both names at once are refused."""
    import gymnasium as gym

    from hcrl_torchrl.envs import BatchedGymnasiumEnv, WorldsEnv

    make = lambda: gym.make("Pendulum-v1")  # noqa: E731
    with pytest.warns(DeprecationWarning) as caught:
        old = WorldsEnv(make_world=make, cost=lambda info: 0.5, step_of=lambda world: None)
    assert {str(w.message).split(" ")[0] for w in caught} >= {"WorldsEnv", "make_world=", "step_of="}
    new = BatchedGymnasiumEnv(make, cost=lambda info: 0.5, lean_step=lambda world: None)
    assert isinstance(old, BatchedGymnasiumEnv)
    for env in (old, new):
        env.set_seed(3)
    torch.manual_seed(0)
    actions = torch.rand(5, 1) * 4 - 2
    td_old, td_new = old.reset(), new.reset()
    for a in actions:
        td_old = old.step(td_old.set("action", a))["next"]
        td_new = new.step(td_new.set("action", a))["next"]
        assert torch.equal(td_old["observation"], td_new["observation"])
    with pytest.raises(TypeError, match="pass create_env_fn or its deprecated name make_world, not both"):
        BatchedGymnasiumEnv(make, make_world=make, cost=lambda info: 0.0)


@pytest.mark.parametrize("planar", [False, True])
def test_velocity_cost_transform_and_info_rule_agree(planar):
    """VelocityCost as a TorchRL transform (for users' own GymEnv pipelines) and its info-dict rule used by
    the native envs give the same cost, including right at and around the threshold."""
    from tensordict import TensorDict

    from hcrl_torchrl.envs import VelocityCost

    rule = VelocityCost(2.0, planar=planar)
    vx = torch.tensor([0.0, 1.9, 2.0, 2.1, -3.0, 1.5], dtype=torch.float64)
    vy = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 1.5], dtype=torch.float64)
    nxt = TensorDict({"x_velocity": vx, "y_velocity": vy}, batch_size=[6])
    out = rule._step(TensorDict({}, batch_size=[6]), nxt)["cost"]
    expected = [rule.cost_from_info({"x_velocity": a, "y_velocity": b}) for a, b in zip(vx.tolist(), vy.tolist())]
    assert out.shape == (6, 1) and out.dtype == torch.float32
    assert out.squeeze(-1).tolist() == expected
    assert expected[:4] == [0.0, 0.0, 0.0, 1.0]  # strictly above the threshold
    assert expected[5] == (1.0 if planar else 0.0)  # planar speed 2.12 > 2, x-velocity 1.5 < 2
    with pytest.raises(ValueError, match="threshold must be a finite number > 0, got 0"):
        VelocityCost(0)


def _random_steps(env, td, steps, gen):
    out = []
    low, high = env.action_spec.space.low, env.action_spec.space.high
    for _ in range(steps):
        td["action"] = low + torch.rand(env.action_spec.shape, generator=gen) * (high - low)
        nxt, td = env.step_and_maybe_reset(td)
        out.append(nxt.clone())
    return out, td


@pytest.mark.parametrize("env_id,num_envs,warmup", [
    ("SafetyHopperVelocity-v1", 3, 1300),  # across the 1000-step time limit: the resets draw from the restored RNG
    ("SafetyAntVelocity-v1", 1, 50),  # reads the torso position (a derived MuJoCo quantity) before each step
    ("SafetyHumanoidVelocity-v1", 1, 30),
    ("SafetyPointGoal1-v0", 2, 60),  # layout RNG, goal resampling, planar root placed in the model
    ("SafetyDoggoGoal1-v0", 1, 20),
])
def test_world_state_continues_every_episode_bit_for_bit(tmp_path, env_id, num_envs, warmup):
    env = make_env(env_id, seed=1, num_envs=num_envs)
    gen = torch.Generator().manual_seed(0)
    _, td = _random_steps(env, env.reset(), warmup, gen)
    torch.save(env.world_state(), tmp_path / "world.pt")
    actions = gen.get_state()
    expected, _ = _random_steps(env, td, 120, gen)
    restored = make_env(env_id, seed=99, num_envs=num_envs)  # another seed: everything comes from the state
    restored.load_world_state(torch.load(tmp_path / "world.pt", weights_only=True))
    first = restored.reset()  # continues the restored episodes instead of starting new ones
    assert (first == td.exclude("action", "next")).all()
    gen.set_state(actions)
    got, _ = _random_steps(restored, first, 120, gen)
    assert all((a == b).all() for a, b in zip(expected, got))
    assert restored.reset()["episode_reward"].abs().sum() == 0  # afterwards, reset() resets again


@pytest.mark.parametrize("env_id", ["SafetyHopperVelocity-v1", "SafetyAntVelocity-v1"])
def test_world_snapshot_with_gym_makes_call_checkers_loads_into_the_lean_chain(env_id):
    """An earlier version built the velocity worlds with all of gym.make's wrappers (OrderEnforcing,
    PassiveEnvChecker, a pass-through quaternion wrapper); a checkpoint of such a world loads into today's
    chain (TimeLimit, plus the quaternion wrapper for free joints) and continues bit for bit, time limit
    included; a chain missing a saved wrapper's counters (TimeLimit) is refused."""
    import gymnasium as gym

    from hcrl_torchrl.envs.velocity import VELOCITY_TASKS, _NormalizedQuaternionReset
    from hcrl_torchrl.envs.worlds import load_world, snapshot_world

    task = VELOCITY_TASKS[env_id]
    legacy = _NormalizedQuaternionReset(gym.make(task.gym_id))
    legacy.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(990):  # random actions: episodes end early; the step count of the current one must carry over
        *_, terminated, _, _ = legacy.step(rng.uniform(-1, 1, legacy.action_space.shape))
        if terminated:
            legacy.reset()
    state = snapshot_world(legacy)
    world = make_env(env_id, seed=0).worlds[0]
    assert len(state["wrappers"]) == 4 and not any(isinstance(w, gym.wrappers.PassiveEnvChecker)
                                                   for w in _wrappers(world))
    load_world(world, state)
    limit = next(w for w in _wrappers(world) if isinstance(w, gym.wrappers.TimeLimit))
    legacy_limit = next(w for w in _wrappers(legacy) if isinstance(w, gym.wrappers.TimeLimit))
    assert limit._elapsed_steps == legacy_limit._elapsed_steps > 0  # the episode's step count carried over
    actions = rng.uniform(-1, 1, (40, *legacy.action_space.shape))
    for action in actions:
        want, got = legacy.step(action), world.step(action)
        np.testing.assert_array_equal(want[0], got[0])
        assert want[1:4] == got[1:4]
        if want[2] or want[3]:
            break
    with pytest.raises(ValueError, match="does not fit"):  # no saved TimeLimit counters
        load_world(make_env(env_id, seed=0).worlds[0], {**state, "wrappers": []})


def _wrappers(world):
    while hasattr(world, "env"):
        yield world
        world = world.env


def test_world_state_of_another_task_is_refused():
    state = make_env("SafetyHopperVelocity-v1", seed=0).world_state()
    with pytest.raises(ValueError, match="does not fit"):
        make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2).load_world_state(state)
    with pytest.raises(ValueError, match="nq=6|does not fit"):
        make_env("SafetyWalker2dVelocity-v1", seed=0).load_world_state(state)


@pytest.mark.parametrize("gym_id,kwargs", [
    ("Hopper-v4", {}), ("Walker2d-v4", {}), ("HalfCheetah-v4", {}), ("Swimmer-v4", {}),
    # settings read from the env: no termination, positions in the observation, a wider health range
    ("Hopper-v4", {"terminate_when_unhealthy": False, "exclude_current_positions_from_observation": False,
                   "healthy_state_range": (-3.0, 3.0)}),
    ("Walker2d-v4", {"healthy_z_range": (0.9, 2.0), "ctrl_cost_weight": 0.1}),
])
def test_lean_step_is_gymnasiums_step_bit_for_bit(gym_id, kwargs):
    """The same actions into two copies of a world, one stepped by Gymnasium, one by lean_step: equal outputs
    (values and types), MuJoCo state and TimeLimit counter at every step, over episodes ended by termination
    and by a short time limit, with resets in between."""
    import warnings

    from gymnasium.wrappers import TimeLimit

    from hcrl_torchrl.envs.lean_step import lean_step

    def world():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return TimeLimit(gym.make(gym_id, **kwargs).unwrapped, max_episode_steps=60)

    ref, lean = world(), world()
    step = lean_step(lean)
    assert step is not None
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for episode in range(4):
        ref.reset(seed=episode), lean.reset(seed=episode)
        for _ in range(60):
            action = rng.uniform(-1.5, 1.5, ref.action_space.shape).astype(np.float32)  # also outside the box
            expected, got = ref.step(action), step(action)
            np.testing.assert_array_equal(got[0], expected[0])
            assert got[0].dtype == expected[0].dtype
            for a, b in zip(got[1:4], expected[1:4]):
                assert a == b and type(a) is type(b), (a, b)
            assert got[4].keys() == expected[4].keys()
            for key in expected[4]:
                assert got[4][key] == expected[4][key] and type(got[4][key]) is type(expected[4][key]), key
            assert lean._elapsed_steps == ref._elapsed_steps
            np.testing.assert_array_equal(lean.unwrapped.data.qacc, ref.unwrapped.data.qacc)
            np.testing.assert_array_equal(lean.unwrapped.data.cfrc_ext, ref.unwrapped.data.cfrc_ext)
            if expected[2] or expected[3]:
                ends["terminated" if expected[2] else "truncated"] += 1
                break
    # every episode ended within the 60-step limit; Hopper and Walker2d fall under random actions unless told
    # not to terminate, so both endings are compared where the robot has both
    assert sum(ends.values()) == 4
    can_fall = gym_id in ("Hopper-v4", "Walker2d-v4") and kwargs.get("terminate_when_unhealthy", True)
    assert (ends["terminated"] > 0) == can_fall, ends
    with pytest.raises(ValueError, match="Action dimension mismatch"):
        step(np.zeros(ref.action_space.shape[0] + 1, dtype=np.float32))


def test_lean_step_declines_other_worlds_and_is_used_by_the_velocity_tasks():
    import copy
    import warnings

    from gymnasium.wrappers import TimeLimit

    from hcrl_torchrl.envs.lean_step import lean_step

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert lean_step(TimeLimit(gym.make("Ant-v4").unwrapped, 10)) is None  # not one of the four robots
        assert lean_step(gym.make("Hopper-v4")) is None  # gym.make's checker wrappers: not this exact chain
        assert lean_step(TimeLimit(gym.make("Hopper-v4", render_mode="rgb_array").unwrapped, 10)) is None
    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2)
    assert all(type(s).__module__.endswith("lean_step") for s in env._world_steps)
    twin = copy.deepcopy(env)  # the copied steps drive the copied worlds, not the original ones
    assert all(s.world is w for s, w in zip(twin._world_steps, twin.worlds))
    ant = make_env("SafetyAntVelocity-v1", seed=0)
    assert ant._world_steps[0] == ant.worlds[0].step


def test_env_shortcuts_forced_to_decline_give_the_same_rollout():
    """Built inside fastpath.declining(), a velocity task steps through Gymnasium's own step and EnvBase's
    whole step pass; its rollout (resets included) equals the shortcuts' bit for bit."""
    from hcrl_torchrl.fastpath import declining

    def rollout(env):
        torch.manual_seed(0)
        td, out = env.reset(), []
        for _ in range(150):
            data, td = env.step_and_maybe_reset(env.rand_action(td))
            out.append(data.clone())
        return out

    fast = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2)
    with declining():
        public = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2)
    assert fast.one_pass_step and not public.one_pass_step
    assert all(s == w.step for s, w in zip(public._world_steps, public.worlds))
    got, want = rollout(fast), rollout(public)
    assert sum(int(d["next", "done"].sum()) for d in want) >= 2  # episodes ended and were reset
    for a, b in zip(got, want):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in b.keys(True, True):
            assert torch.equal(a[key], b[key]), key


def test_env_shortcuts_decline_when_the_upstream_code_changed(monkeypatch):
    """A Gymnasium or TorchRL whose mirrored code is not the pinned one (here: a step replaced) makes lean_step
    and the one-pass step decline, naming why."""
    from gymnasium.envs.mujoco.hopper_v4 import HopperEnv
    from torchrl.envs import EnvBase

    from hcrl_torchrl.envs.lean_step import GYMNASIUM_STEP_PIN, lean_step_decision
    from hcrl_torchrl.envs.worlds import ENVBASE_STEP_PIN

    original_step, original_env_step = HopperEnv.step, EnvBase.step

    def patched_step(self, action):  # same behaviour, other source: the pin cannot tell, so it declines
        return original_step(self, action)

    def patched_env_step(self, tensordict):
        return original_env_step(self, tensordict)

    monkeypatch.setattr(HopperEnv, "step", patched_step)
    monkeypatch.setattr(EnvBase, "step", patched_env_step)
    for pin in (GYMNASIUM_STEP_PIN, ENVBASE_STEP_PIN):
        pin.reset()
    try:
        env = make_env("SafetyHopperVelocity-v1", seed=0)
        assert not env.one_pass_step and "not the code this shortcut mirrors" in env.one_pass_step.reason
        decision = lean_step_decision(env.worlds[0])
        assert not decision and "not the code this shortcut mirrors" in decision.reason
        assert env._world_steps[0] == env.worlds[0].step
        env.rollout(20)  # and it runs, through the public paths
    finally:
        monkeypatch.undo()
        for pin in (GYMNASIUM_STEP_PIN, ENVBASE_STEP_PIN):
            pin.reset()
