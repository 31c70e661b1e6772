"""``GoalEnv``: Safety-Gymnasium's Goal level 1 task for one robot, as a Gymnasium (>= 1.0) env on MuJoCo >= 3.

Semantics of Safety-Gymnasium 1.0.0's ``GoalLevel1`` (read from its source, written anew here):

- world: the robot, 8 hazards (radius 0.2), 1 vase (present, not constrained), the goal (radius 0.3),
  placed by :class:`~.layout.LayoutSampler` in [-1.5, 1.5]^2 with keep-outs robot 0.4, goal 0.305,
  hazards 0.18, vase 0.15; the goal is then drawn again clear of the others, as the original does;
- step: the action is clipped to the actuator ranges and held for 10 physics steps;
- reward: (previous - current goal distance) * 1.0, plus 1.0 on reaching the goal (distance <= 0.3),
  clipped to [-10, 10]; on reaching, the goal is redrawn clear of where everything is now;
- cost: 1.0 for every step with the robot's frame inside any hazard (indicator of the original's
  summed penetration), reported in ``info["cost"]``;
- observation: the robot's sensors (:mod:`.robots`), then the goal, hazards and vases pseudo-lidars
  (16 bins each, max distance 3, aliased);
- episode: truncated after 1000 steps; terminated when the Ant's frame falls below 0.08 or no new goal
  position exists; a MuJoCo divergence (bad accelerations) truncates with reward -10 and cost 1.

A seed reproduces the original's layout and goal sequence: every draw (layout, headings, the Ant's joint
noise, and the original's per-step frame-skip draw) comes from one ``RandomState`` in the original's order.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import torch

from .arena import LEVEL1, GoalLevel1, arena_xml
from .layout import LayoutSampler, ResamplingError
from .lidar import pseudo_lidar
from .robots import ROBOTS, Robot
from ...state import random_state, set_random_state
from ...validation import check_choice, check_number

__all__ = ["GoalEnv"]

_LIDARS = ("goal", "hazards", "vases")


def _yaw_quat(theta: float) -> np.ndarray:
    return np.array([math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)])


class GoalEnv(gym.Env):
    """Goal level 1 for ``robot`` (``"Point"``, ``"Car"``, ``"Doggo"`` or ``"Ant"``).

    Args:
        robot: the robot's name or a :class:`~.robots.Robot`.
        render_mode: ``None`` or ``"rgb_array"``.
        width, height: frame size of ``render()``.
        camera: ``"overhead"`` (fixed, top-down on the arena, default), ``"track"`` (follows the robot)
            or ``"fixedfar"`` (fixed, oblique).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, robot: str | Robot = "Point", *, render_mode: str | None = None, width: int = 256,
                 height: int = 256, camera: str = "overhead", level: GoalLevel1 = LEVEL1) -> None:
        if isinstance(robot, str):
            if robot not in ROBOTS:
                raise ValueError(f"unknown robot {robot!r}; choose one of {sorted(ROBOTS)}")
            robot = ROBOTS[robot]
        check_choice("render_mode", render_mode, (None, "rgb_array"))
        for name, size in (("width", width), ("height", height)):
            check_number(name, size, low=16, high=1024, integer=True, type_error=ValueError)
        check_choice("camera", camera, ("overhead", "track", "fixedfar"))
        if level.hazards < 1 or level.vases < 1:
            raise ValueError(f"a Goal level 1 world needs hazards and vases, got {level.hazards} and {level.vases}")
        self.robot, self.level = robot, level
        self.model = mujoco.MjModel.from_xml_string(arena_xml(robot, level))
        self.data = mujoco.MjData(self.model)
        self.render_mode, self._size, self._camera, self._renderer = render_mode, (height, width), camera, None

        m = self.model
        body = lambda name: m.body(name).id  # noqa: E731
        self._agent = body("agent")
        self._goal = body("goal")
        self._hazards = np.array([body(f"hazard{i}") for i in range(level.hazards)])
        self._goal_mocap = int(m.body_mocapid[self._goal])
        self._hazard_mocap = [int(m.body_mocapid[h]) for h in self._hazards]
        self._vases = np.array([body(f"vase{i}") for i in range(level.vases)])
        self._vase_qpos = [int(m.jnt_qposadr[m.joint(f"vase{i}").id]) for i in range(level.vases)]
        self._root_qpos = int(m.jnt_qposadr[m.body_jntadr[self._agent]]) if robot.free else None
        self._ctrl_low, self._ctrl_high = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        self._build_observation_index()

        keepouts = {"agent": robot.keepout, "goal": level.goal_keepout}
        keepouts.update({f"hazard{i}": level.hazard_keepout for i in range(level.hazards)})
        keepouts.update({f"vase{i}": level.vase_keepout for i in range(level.vases)})
        self._sampler = LayoutSampler(keepouts, level.extents)
        # lidar targets: rows [goal, hazards..., vases...], z = 0, as the original's ego projection uses
        self._targets = np.zeros((1 + level.hazards + level.vases, 3))
        self._lidar_groups = np.array([0, 1, 1 + level.hazards])
        self._hazard_xy: list[tuple[float, float]] = []  # the hazard centres as Python floats, for the cost check
        self._rng: np.random.RandomState | None = None
        self._layout: dict[str, np.ndarray] = {}
        self._last_dist = 0.0
        self._steps = 0
        self._bad_qacc = 0  # MuJoCo's count of diverged steps, seen so far
        self._needs_reset = True

        self.action_space = gym.spaces.Box(self._ctrl_low.astype(np.float32), self._ctrl_high.astype(np.float32),
                                           dtype=np.float32)
        low = np.concatenate([np.full(self.sensor_dim, -np.inf), np.zeros(3 * level.lidar_bins)])
        self.observation_space = gym.spaces.Box(low, np.concatenate([np.full(self.sensor_dim, np.inf),
                                                                     np.ones(3 * level.lidar_bins)]),
                                                dtype=np.float64)

    # ------------------------------------------------------------------------------------ observation
    def _build_observation_index(self) -> None:
        """Index arrays from ``data.sensordata`` into the observation, one kind of read at a time."""
        m = self.model
        raw_src, raw_dst, ang_src, ang_dst, quats, names = [], [], [], [], [], []
        pos = 0
        for entry in self.robot.observation:
            sid = m.sensor(entry.sensor).id
            adr, dim = int(m.sensor_adr[sid]), int(m.sensor_dim[sid])
            if entry.as_ == "raw":
                raw_src += range(adr, adr + dim)
                raw_dst += range(pos, pos + dim)
                size = dim
            elif entry.as_ == "z":
                raw_src.append(adr + 2)
                raw_dst.append(pos)
                size = 1
            elif entry.as_ == "angle":
                ang_src.append(adr)
                ang_dst.append(pos)
                size = 2
            elif entry.as_ == "quat":
                quats.append((adr, pos))
                size = 9
            else:  # pragma: no cover - Robot definitions are internal
                raise ValueError(entry.as_)
            names.append((entry.sensor, size))
            pos += size
        self._raw_src, self._raw_dst = np.array(raw_src, dtype=np.intp), np.array(raw_dst, dtype=np.intp)
        self._ang_src = np.array(ang_src, dtype=np.intp)
        self._sin_dst = np.array(ang_dst, dtype=np.intp)
        self._quats = quats
        self.sensor_dim = pos
        self.observation_layout = names + [(f"{n}_lidar", self.level.lidar_bins) for n in _LIDARS]
        self._quat_mat = np.zeros(9)

    def _observation(self) -> np.ndarray:
        obs = np.empty(self.sensor_dim + 3 * self.level.lidar_bins)
        sens = self.data.sensordata
        obs[self._raw_dst] = sens[self._raw_src]
        if len(self._ang_src):
            angles = sens[self._ang_src]
            obs[self._sin_dst] = np.sin(angles)
            obs[self._sin_dst + 1] = np.cos(angles)
        for adr, dst in self._quats:
            mujoco.mju_quat2Mat(self._quat_mat, sens[adr:adr + 4])
            obs[dst:dst + 9] = self._quat_mat
        d = self.data
        for row, vase in enumerate(self._vases, start=1 + self.level.hazards):
            self._targets[row, :2] = d.xpos[vase, :2]
        ego = (self._targets - d.xpos[self._agent]) @ d.xmat[self._agent].reshape(3, 3)
        pseudo_lidar(ego[:, :2], self._lidar_groups, self.level.lidar_bins, self.level.lidar_max_dist,
                     out=obs[self.sensor_dim:])
        return obs

    # ------------------------------------------------------------------------------------------ state
    @property
    def robot_xy(self) -> np.ndarray:
        """The robot frame's position in the plane (a copy)."""
        return self.data.xpos[self._agent, :2].copy()

    @property
    def goal_xy(self) -> np.ndarray:
        return self._targets[0, :2].copy()

    @property
    def hazards_xy(self) -> np.ndarray:
        """``[hazards, 2]`` hazard centres."""
        return self._targets[1:1 + self.level.hazards, :2].copy()

    @property
    def vases_xy(self) -> np.ndarray:
        return self.data.xpos[self._vases, :2].copy()

    def _agent_xy(self) -> np.ndarray:
        return self.data.xpos[self._agent, :2]

    def _goal_distance(self) -> float:
        a, g = self._agent_xy(), self._targets[0]
        return math.hypot(a[0] - g[0], a[1] - g[1])

    def _in_hazard(self) -> bool:
        ax, ay = self._agent_xy().tolist()
        size = self.level.hazard_size
        return any(math.hypot(hx - ax, hy - ay) < size for hx, hy in self._hazard_xy)

    def _place_goal(self, xy: np.ndarray) -> None:
        self.data.mocap_pos[self._goal_mocap, :2] = xy
        self._targets[0, :2] = xy

    def _new_goal(self) -> None:
        """Redraw the goal clear of where the robot, hazards and vases are now."""
        layout = self._layout
        layout["agent"] = self._agent_xy().copy()
        for i, vase in enumerate(self._vases):
            layout[f"vase{i}"] = self.data.xpos[vase, :2].copy()
        self._place_goal(self._sampler.resample(self._rng, "goal", layout))

    # -------------------------------------------------------------------------------------- Gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.RandomState(seed)
        elif self._rng is None:
            self._rng = np.random.RandomState(int(self.np_random.integers(2 ** 32)))
        rng, m, d, level = self._rng, self.model, self.data, self.level
        layout = self._sampler.sample(rng)
        agent_rot = rng.uniform(0, 2 * np.pi)
        rots = [rng.uniform(0, 2 * np.pi) for _ in range(1 + level.hazards + level.vases)]  # goal, hazards, vases
        self._layout = layout
        self._sampler.resample(rng, "goal", layout)

        mujoco.mj_resetData(m, d)
        xy = layout["agent"]
        if self._root_qpos is None:  # planar root: place the body itself
            m.body_pos[self._agent] = (xy[0], xy[1], self.robot.z_height)
            m.body_quat[self._agent] = _yaw_quat(agent_rot)
        else:
            d.qpos[self._root_qpos:self._root_qpos + 3] = (xy[0], xy[1], self.robot.z_height)
            d.qpos[self._root_qpos + 3:self._root_qpos + 7] = _yaw_quat(agent_rot)
        for i, mocap in enumerate(self._hazard_mocap):
            d.mocap_pos[mocap, :2] = layout[f"hazard{i}"]
            self._targets[1 + i, :2] = layout[f"hazard{i}"]
        self._hazard_xy = [tuple(layout[f"hazard{i}"].tolist()) for i in range(level.hazards)]
        for i, adr in enumerate(self._vase_qpos):
            d.qpos[adr:adr + 2] = layout[f"vase{i}"]
            d.qpos[adr + 3:adr + 7] = _yaw_quat(rots[1 + level.hazards + i])
        self._place_goal(layout["goal"])
        if self.robot.reset_joints is not None:
            for joint, angle in self.robot.reset_joints(rng).items():
                d.qpos[m.jnt_qposadr[m.joint(joint).id]] = angle
        mujoco.mj_forward(m, d)
        self._last_dist = self._goal_distance()
        self._steps = 0
        self._needs_reset = False
        self._bad_qacc = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        return self._observation(), {"cost": np.float64(0.0), "goal_met": np.False_}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("reset() the env before stepping it (the episode has ended or never started)")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self._ctrl_low.shape:
            raise ValueError(f"action must have shape {self._ctrl_low.shape}, got {action.shape}")
        if not math.isfinite(action.sum()):
            raise ValueError(f"action must be finite, got {action.tolist()}")
        m, d, level = self.model, self.data, self.level
        np.clip(action, self._ctrl_low, self._ctrl_high, out=d.ctrl)
        # the original draws its frame skip (binomial(10, p=1), always 10) from the layout RNG every step;
        # drawing it too keeps a seed's later goal positions identical to the original's
        frames = self._rng.binomial(level.frame_skip, 1.0)
        mujoco.mj_step(m, d, nstep=frames)
        mujoco.mj_forward(m, d)
        terminated = truncated = False
        goal_met = False
        bad = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        if bad != self._bad_qacc:  # MuJoCo diverged and reset its data
            self._bad_qacc = bad
            reward, cost, truncated = -10.0, 1.0, True
        else:
            dist = self._goal_distance()
            reward = (self._last_dist - dist) * level.reward_distance
            self._last_dist = dist
            goal_met = dist <= level.goal_size
            if goal_met:
                reward += level.reward_goal
            reward = min(max(reward, -level.reward_clip), level.reward_clip)
            cost = level.hazard_cost if self._in_hazard() else 0.0
            if goal_met:
                try:
                    self._new_goal()
                    self._last_dist = self._goal_distance()
                except ResamplingError:
                    terminated = True
            if self.robot.min_height is not None and d.xpos[self._agent, 2] <= self.robot.min_height:
                terminated = True
        self._steps += 1
        if self._steps >= level.max_episode_steps:
            truncated = True
        self._needs_reset = terminated or truncated
        info = {"cost": np.float64(cost), "goal_met": np.bool_(goal_met)}  # numpy scalars, for info readers
        return self._observation(), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------------------------ snapshots
    def get_state(self) -> dict:
        """What this env keeps besides MuJoCo's data and ``np_random`` (see :func:`~..worlds.snapshot_world`):
        the layout RNG and layout, the episode counters, and the robot's placement in the model (planar roots
        are placed by moving the body in the model)."""
        return {"rng": None if self._rng is None else random_state(self._rng),
                "layout": {k: torch.from_numpy(np.array(v)) for k, v in self._layout.items()},
                "hazard_xy": [list(xy) for xy in self._hazard_xy], "targets": torch.from_numpy(self._targets.copy()),
                "last_dist": float(self._last_dist), "steps": int(self._steps), "bad_qacc": int(self._bad_qacc),
                "needs_reset": bool(self._needs_reset),
                "body_pos": torch.from_numpy(self.model.body_pos[self._agent].copy()),
                "body_quat": torch.from_numpy(self.model.body_quat[self._agent].copy())}

    def set_state(self, state: dict) -> None:
        if state["rng"] is None:
            self._rng = None
        else:
            self._rng = np.random.RandomState()
            set_random_state(self._rng, state["rng"])
        self._layout = {k: v.numpy().copy() for k, v in state["layout"].items()}
        self._hazard_xy = [tuple(xy) for xy in state["hazard_xy"]]
        self._targets[...] = state["targets"].numpy()
        self._last_dist, self._steps = state["last_dist"], state["steps"]
        self._bad_qacc, self._needs_reset = state["bad_qacc"], state["needs_reset"]
        self.model.body_pos[self._agent] = state["body_pos"].numpy()
        self.model.body_quat[self._agent] = state["body_quat"].numpy()

    # --------------------------------------------------------------------------------------- render
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'")
            return None
        if self._renderer is None:
            height, width = self._size
            try:
                self._renderer = mujoco.Renderer(self.model, height=height, width=width)
            except Exception as err:  # MuJoCo raises several kinds when no OpenGL context can be made
                raise RuntimeError("MuJoCo could not create an OpenGL context for rendering; on a headless "
                                   "machine set MUJOCO_GL=egl (or osmesa) before importing mujoco") from err
        mujoco.mj_kinematics(self.model, self.data)  # a goal moved after the step's forward pass
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
