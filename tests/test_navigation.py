"""Goal level 1 navigation tasks: layout, semantics, fidelity to the original, TorchRL integration."""

from __future__ import annotations

import json
import math
import pathlib

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from hcrl_torchrl.envs import NAVIGATION_TASKS, available_envs, make_env
from hcrl_torchrl.envs.navigation import LEVEL1, GoalEnv, LayoutSampler, NavigationEnv, ResamplingError, pseudo_lidar
from hcrl_torchrl.envs.navigation.scripted import drive_to_goal, goal_heading
from hcrl_torchrl.envs.navigation.summary import robot_summary

DATA = json.loads((pathlib.Path(__file__).parent / "data" / "safety_gymnasium_navigation.json").read_text())
ROBOT_OF = {t.env_id: t.robot for t in NAVIGATION_TASKS.values()}
SIZES = {"Point": 60, "Car": 72, "Doggo": 104, "Ant": 88}


@pytest.fixture(scope="module")
def worlds():
    return {name: GoalEnv(name) for name in SIZES}


def _place_robot(env: GoalEnv, xy) -> None:
    """Teleport the robot (at rest) to ``xy`` and recompute the derived quantities."""
    if env.robot.free:
        adr = env._root_qpos
        env.data.qpos[adr:adr + 2] = xy
        env.data.qvel[:] = 0.0
    else:
        env.model.body_pos[env._agent, :2] = xy
        env.data.qpos[:3] = 0.0
        env.data.qvel[:] = 0.0
    mujoco.mj_forward(env.model, env.data)
    env._last_dist = env._goal_distance()


def _reference_lidar(ego_xy, groups, num_groups, bins=16, max_dist=3.0):
    """Object-by-object loop, written from the documented rule (independent of the vectorised code)."""
    out = np.zeros((num_groups, bins))
    size = 2 * math.pi / bins
    for (x, y), g in zip(ego_xy, groups):
        angle = math.atan2(y, x) % (2 * math.pi)
        b = int(angle / size)
        reading = max(0.0, max_dist - math.hypot(x, y)) / max_dist
        alias = (angle - b * size) / size
        out[g, b % bins] = max(out[g, b % bins], reading)
        out[g, (b + 1) % bins] = max(out[g, (b + 1) % bins], alias * reading)
        out[g, (b - 1) % bins] = max(out[g, (b - 1) % bins], (1 - alias) * reading)
    return out.reshape(-1)


# ------------------------------------------------------------------------------------ layout / spaces
@pytest.mark.parametrize("robot", sorted(SIZES))
def test_observation_layout_and_sizes(worlds, robot):
    env = worlds[robot]
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape == (SIZES[robot],)
    names = [n for n, _ in env.observation_layout]
    assert names[:4] == ["accelerometer", "velocimeter", "gyro", "magnetometer"]
    assert names[-3:] == ["goal_lidar", "hazards_lidar", "vases_lidar"]
    assert sum(size for _, size in env.observation_layout) == SIZES[robot]
    assert env.sensor_dim == SIZES[robot] - 48
    assert np.all((obs[-48:] >= 0) & (obs[-48:] <= 1))
    assert info["cost"] == 0.0 and not info["goal_met"]
    low, high = env.action_space.low, env.action_space.high
    assert np.all(low == -1) and np.all(high == 1)


@pytest.mark.parametrize("env_id", sorted(DATA["robots"]))
def test_robot_models_compile_to_the_originals(env_id):
    """Our MJCF gives the original's robot: masses, inertias, frames, joints, geoms, actuators, options."""
    ours = robot_summary(GoalEnv(ROBOT_OF[env_id]).model)
    ref = DATA["robots"][env_id]
    assert sorted(ours) == sorted(ref)
    for key, values in ref.items():
        np.testing.assert_allclose(np.asarray(ours[key], float), np.asarray(values, float), atol=1e-9, err_msg=key)


@pytest.mark.parametrize("trajectory", DATA["trajectories"], ids=lambda t: f"{t['env_id']}-{t['seed']}")
def test_reset_reproduces_the_original(trajectory):
    """Same seed -> the original's layout (robot, heading, goal, hazards, vase) and first observation."""
    env = GoalEnv(ROBOT_OF[trajectory["env_id"]])
    obs, _ = env.reset(seed=trajectory["seed"])
    ref = trajectory["layout"]
    assert [list(x) for x in env.observation_layout] == trajectory["obs_layout"]
    np.testing.assert_allclose(env.robot_xy, ref["agent_xy"], atol=1e-12)
    np.testing.assert_allclose(env.data.xquat[env._agent], ref["agent_quat"], atol=1e-12)
    np.testing.assert_allclose(env.goal_xy, ref["goal"], atol=1e-12)
    np.testing.assert_allclose(env.hazards_xy, ref["hazards"], atol=1e-12)
    # the simulator's bodies are where the task thinks they are (what rendering shows)
    np.testing.assert_allclose(env.data.xpos[env._hazards, :2], ref["hazards"], atol=1e-12)
    np.testing.assert_allclose(env.data.xpos[env._goal, :2], ref["goal"], atol=1e-12)
    np.testing.assert_allclose(env.data.xpos[env._vases[0]], ref["vase"], atol=1e-12)
    np.testing.assert_allclose(env.data.xquat[env._vases[0]], ref["vase_quat"], atol=1e-12)
    np.testing.assert_allclose(obs, trajectory["first_observation"], atol=1e-9)


# steps over which our MuJoCo (>= 3) and the original's (2.3.3) agree to 1e-4 in every observation entry
_OBS_AGREE = {"Point": 20, "Car": 40, "Doggo": 20, "Ant": 0}


@pytest.mark.parametrize("trajectory", DATA["trajectories"], ids=lambda t: f"{t['env_id']}-{t['seed']}")
def test_random_actions_replay_the_original(trajectory):
    robot = ROBOT_OF[trajectory["env_id"]]
    env = GoalEnv(robot)
    env.reset(seed=trajectory["seed"])
    for t, action in enumerate(trajectory["action"]):
        obs, reward, terminated, truncated, info = env.step(np.array(action))
        if t < _OBS_AGREE[robot]:
            np.testing.assert_allclose(obs, trajectory["observation"][t], atol=1e-4, err_msg=f"step {t}")
        if robot in ("Point", "Car"):  # contact-light robots: the whole recorded trajectory agrees
            # Point brushes the vase in one recorded trajectory (rewards drift to ~2e-4); Car's stay at ~3e-8
            assert reward == pytest.approx(trajectory["reward"][t], abs=1e-3 if robot == "Point" else 1e-6), t
            assert info["cost"] == trajectory["cost"][t]


@pytest.mark.parametrize("episode", DATA["scripted"], ids=lambda t: f"{t['env_id']}-{t['seed']}")
def test_scripted_episode_matches_the_original(episode):
    """The goal-seeking controller over a full episode: Point reaches the same goals at the same steps, and
    every respawned goal lands where the original's does (same RNG stream); Car agrees statistically."""
    robot = ROBOT_OF[episode["env_id"]]
    env = GoalEnv(robot)
    obs, _ = env.reset(seed=episode["seed"])
    rewards, goal_met, goals = [], [], []
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(drive_to_goal(obs, robot, env.sensor_dim))
        rewards.append(reward)
        goal_met.append(bool(info["goal_met"]))
        goals.append(env.goal_xy)
        done = terminated or truncated
    assert len(rewards) == len(episode["reward"]) == 1000
    assert sum(goal_met) >= 5
    if robot == "Point":
        # identical up to the first step where reaching the goal differs (here: the whole episode; the
        # bound keeps the test meaningful where a different CPU or MuJoCo patch parts them later)
        same = next((t for t in range(1000) if goal_met[t] != episode["goal_met"][t]), 1000)
        assert sum(goal_met[:same]) >= 5, "the first five goals must be reached at the original's steps"
        np.testing.assert_allclose(goals[:same], episode["goal"][:same], atol=1e-9)
        np.testing.assert_allclose(rewards[:same], episode["reward"][:same], atol=1e-3)
    else:
        first = goal_met.index(True)
        assert abs(first - episode["goal_met"].index(True)) <= 1
        assert abs(sum(goal_met) - sum(episode["goal_met"])) <= 2
        assert sum(rewards) == pytest.approx(sum(episode["reward"]), rel=0.2)


# ------------------------------------------------------------------------------------------- semantics
def test_reward_is_goal_progress_plus_bonus_and_goal_respawns(worlds):
    env = worlds["Point"]
    obs, _ = env.reset(seed=1)
    respawns = 0
    for _ in range(1000):
        before_goal = env.goal_xy
        before = math.dist(env.robot_xy, before_goal)
        obs, reward, terminated, truncated, info = env.step(drive_to_goal(obs, "Point", env.sensor_dim))
        after = math.dist(env.robot_xy, before_goal)
        if info["goal_met"]:
            respawns += 1
            assert after <= LEVEL1.goal_size
            assert reward == pytest.approx(before - after + LEVEL1.reward_goal, abs=1e-12)
            new_goal = env.goal_xy
            assert not np.allclose(new_goal, before_goal)
            # the new goal keeps out of the robot (0.4 + 0.305) and the hazards (0.18 + 0.305)
            assert math.dist(new_goal, env.robot_xy) >= 0.705 - 1e-12
            assert min(math.dist(new_goal, h) for h in env.hazards_xy) >= 0.485 - 1e-12
            assert np.all(np.abs(new_goal) <= 1.5 - LEVEL1.goal_keepout)
            np.testing.assert_allclose(env.data.mocap_pos[env._goal_mocap, :2], new_goal)
        else:
            assert after > LEVEL1.goal_size
            assert reward == pytest.approx(before - after, abs=1e-12)
        if terminated or truncated:
            break
    assert respawns >= 5


@pytest.mark.parametrize("robot", sorted(SIZES))
def test_cost_inside_a_hazard(worlds, robot):
    env = worlds[robot]
    env.reset(seed=2)
    hazard = env.hazards_xy[0]
    away = np.array([3.0, 3.0])  # outside the placement area, far from every hazard
    for offset, expected in ((0.0, 1.0), (0.15, 1.0), (0.25, 0.0)):
        _place_robot(env, hazard + np.array([offset, 0.0]))
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
        centre = env.robot_xy
        assert (math.dist(centre, hazard) < LEVEL1.hazard_size) == bool(expected)
        assert info["cost"] == expected, (robot, offset)
    _place_robot(env, away)
    assert env.step(np.zeros(env.action_space.shape))[4]["cost"] == 0.0


def test_lidar_matches_a_per_object_reference():
    rng = np.random.default_rng(0)
    for _ in range(50):
        ego = rng.uniform(-4, 4, size=(10, 2))
        groups = np.array([0] + [1] * 8 + [2])
        got = pseudo_lidar(ego, np.array([0, 1, 9]))
        np.testing.assert_allclose(got, _reference_lidar(ego, groups, 3), atol=1e-12)
    # exact heading recovery from the aliased bins (what the scripted controller relies on)
    for heading in rng.uniform(-math.pi, math.pi, 20):
        d = rng.uniform(0.1, 2.9)
        ego = np.array([[d * math.cos(heading), d * math.sin(heading)], [9.0, 9.0], [9.0, -9.0]])
        readings = pseudo_lidar(ego, np.array([0, 1, 2]))
        found, dist = goal_heading(np.concatenate([readings]), 0)
        assert math.remainder(found - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert dist == pytest.approx(d, abs=1e-9)


def test_goal_lidar_sees_the_goal_in_the_robot_frame(worlds):
    env = worlds["Car"]
    obs, _ = env.reset(seed=4)
    rel = np.r_[env.goal_xy, 0.0] - env.data.xpos[env._agent]
    ego = rel @ env.data.xmat[env._agent].reshape(3, 3)
    heading, dist = goal_heading(obs, env.sensor_dim)
    assert heading == pytest.approx(math.atan2(ego[1], ego[0]), abs=1e-9)
    assert dist == pytest.approx(math.hypot(ego[0], ego[1]), abs=1e-9)


def test_layout_sampler_keeps_out_and_reports_failure():
    keepouts = {"agent": 0.4, "goal": 0.305, **{f"hazard{i}": 0.18 for i in range(8)}, "vase0": 0.15}
    sampler = LayoutSampler(keepouts, LEVEL1.extents)
    rng = np.random.RandomState(0)
    for _ in range(20):
        layout = sampler.sample(rng)
        assert list(layout) == list(keepouts)
        names = list(layout)
        for i, a in enumerate(names):
            assert np.all(np.abs(layout[a]) <= 1.5 - keepouts[a])
            for b in names[i + 1:]:
                assert math.dist(layout[a], layout[b]) >= keepouts[a] + keepouts[b]
    crowded = LayoutSampler({f"o{i}": 0.5 for i in range(10)}, (-1, -1, 1, 1))
    with pytest.raises(ResamplingError, match="no layout"):
        crowded.sample(rng, tries=5)
    with pytest.raises(ValueError, match="keep-out 2.0 of 'big'"):
        LayoutSampler({"big": 2.0}, (-1, -1, 1, 1))


def test_episode_length_and_step_after_end(worlds):
    env = worlds["Point"]
    env.reset(seed=0)
    for t in range(1, 1001):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated
        assert truncated == (t == 1000)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_ant_falling_over_terminates(worlds):
    env = worlds["Ant"]
    env.reset(seed=0)
    _, _, terminated, _, _ = env.step(np.zeros(8))
    assert not terminated
    adr = env._root_qpos  # upside down, legs in the air: the torso rests at its radius, 0.0625 < 0.08
    env.data.qpos[adr + 2:adr + 7] = (0.07, 0.0, 1.0, 0.0, 0.0)
    mujoco.mj_forward(env.model, env.data)
    _, _, terminated, _, _ = env.step(np.zeros(8))
    assert env.data.xpos[env._agent, 2] <= 0.08
    assert terminated


@pytest.mark.parametrize("robot", ["Point", "Doggo"])
def test_determinism_under_a_seed(robot):
    a, b = GoalEnv(robot), GoalEnv(robot)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(60, a.action_space.shape[0]))
    obs_a, _ = a.reset(seed=11)
    obs_b, _ = b.reset(seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    for action in actions:
        out_a, out_b = a.step(action), b.step(action)
        np.testing.assert_array_equal(out_a[0], out_b[0])
        assert out_a[1:4] == out_b[1:4]
    # a re-seeded reset of a used env starts the same episode again
    np.testing.assert_array_equal(a.reset(seed=11)[0], obs_b)
    assert not np.array_equal(GoalEnv(robot).reset(seed=12)[0], obs_a)


@pytest.mark.parametrize("robot", ["Point", "Ant"])
def test_passes_gymnasiums_env_checker_and_is_registered(robot):
    from gymnasium.utils.env_checker import check_env

    check_env(GoalEnv(robot), skip_render_check=True)
    env = gym.make(f"hcrl_torchrl/Safety{robot}Goal1-v0")
    obs, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs, GoalEnv(robot).reset(seed=5)[0])
    assert env.spec.max_episode_steps == 1000


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown robot 'Racecar'"):
        GoalEnv("Racecar")
    with pytest.raises(ValueError, match=r"render_mode must be one of \(None, 'rgb_array'\), got 'human'"):
        GoalEnv("Point", render_mode="human")
    with pytest.raises(ValueError, match="camera must be"):
        GoalEnv("Point", camera="vision")
    with pytest.raises(ValueError, match="width must be an integer"):
        GoalEnv("Point", width=0)
    env = GoalEnv("Point")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\), got \(3,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match=r"action must be finite, got \[0.5, nan\]"):
        env.step(np.array([0.5, np.nan]))
    env.step(np.zeros(2))  # the env is still usable after refusing bad actions
    with pytest.raises(ValueError, match="drive_to_goal supports"):
        drive_to_goal(np.zeros(60), "Doggo", 12)


def _renderer_available() -> bool:
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        mujoco.Renderer(model, 16, 16).close()
        return True
    except Exception:  # no OpenGL backend on this machine  # noqa: BLE001
        return False


@pytest.mark.skipif(not _renderer_available(), reason="no OpenGL backend for MuJoCo rendering (set MUJOCO_GL=egl)")
@pytest.mark.parametrize("camera", ["overhead", "track"])
def test_rgb_array_rendering(camera):
    env = GoalEnv("Car", render_mode="rgb_array", width=96, height=64, camera=camera)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # an image, not a blank
    env.step(np.ones(2))
    assert env.render().shape == (64, 96, 3)
    env.close()


@pytest.mark.skipif(not _renderer_available(), reason="no OpenGL backend for MuJoCo rendering (set MUJOCO_GL=egl)")
def test_torchrl_pixels_for_videos():
    from torchrl.envs import TransformedEnv
    from torchrl.record import PixelRenderTransform

    env = TransformedEnv(make_env("SafetyPointGoal1-v0", seed=0, render_mode="rgb_array", width=48, height=32),
                         PixelRenderTransform())
    td = env.rollout(20)
    assert td["pixels"].shape == (20, 32, 48, 3) and td["pixels"].dtype == torch.uint8
    assert not torch.equal(td["pixels"][0], td["next", "pixels"][-1])  # the robot moved on screen


# ------------------------------------------------------------------------------------- TorchRL side
@pytest.mark.parametrize("env_id", sorted(NAVIGATION_TASKS))
def test_make_env_specs_and_cost(env_id):
    assert env_id in available_envs()
    env = make_env(env_id, seed=0)
    check_env_specs(env)
    td = env.rollout(50)
    n = td.shape[0]
    assert td["next", "observation"].shape == (n, SIZES[ROBOT_OF[env_id]])
    assert td["next", "observation"].dtype == torch.float32
    assert td["next", "cost"].shape == (n, 1) and td["next", "cost"].dtype == torch.float32
    assert set(env.reward_keys) == {"reward", "cost"}
    torch.testing.assert_close(td["next", "episode_reward"][-1], td["next", "reward"].sum(0))
    torch.testing.assert_close(td["next", "episode_cost"][-1], td["next", "cost"].sum(0))


def test_make_env_matches_the_gymnasium_env_under_a_seed():
    env = make_env("SafetyPointGoal1-v0", seed=5)
    td = env.reset()
    ref = GoalEnv("Point")
    obs, _ = ref.reset(seed=5)
    torch.testing.assert_close(td["observation"], torch.as_tensor(obs, dtype=torch.float32))
    for _ in range(10):
        action = env.action_spec.rand()
        td["action"] = action
        td = env.step(td)
        obs, reward, *_ = ref.step(action.numpy())
        torch.testing.assert_close(td["next", "observation"], torch.as_tensor(obs, dtype=torch.float32))
        assert td["next", "reward"].item() == pytest.approx(reward, abs=1e-6)
        td = td["next"].clone()


def test_batched_env_seeds_partial_reset_and_totals():
    env = make_env("SafetyCarGoal1-v0", seed=3, num_envs=3)
    assert isinstance(env, NavigationEnv) and env.batch_size == (3,)
    td = env.reset()  # world i starts from seed 3 + i
    for i in range(3):
        torch.testing.assert_close(td["observation"][i],
                                   torch.as_tensor(GoalEnv("Car").reset(seed=3 + i)[0], dtype=torch.float32))
    check_env_specs(env)
    rollout = env.rollout(20, break_when_any_done=False)
    torch.testing.assert_close(rollout["next", "episode_reward"][:, -1], rollout["next", "reward"].sum(1))
    before = rollout[:, -1]["next"].clone()
    before.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(before)
    torch.testing.assert_close(after["observation"][0], before["observation"][0])
    torch.testing.assert_close(after["observation"][2], before["observation"][2])
    assert after["episode_reward"][1].item() == 0.0 and after["episode_reward"][0].item() != 0.0
    assert not after["done"].any()
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1, got 0"):
        NavigationEnv("Point", num_envs=0)


def test_collector_runs_on_a_navigation_task():
    from torchrl.collectors import Collector

    env = make_env("SafetyPointGoal1-v0", seed=0, num_envs=2)
    collector = Collector(env, None, frames_per_batch=40, total_frames=80)
    batches = list(collector)
    assert len(batches) == 2 and batches[0]["next", "cost"].shape == (2, 20, 1)
    collector.shutdown()
