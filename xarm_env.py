"""A MuJoCo xArm7 tabletop benchmark: the stand-in for the paper's RoboCasa,
LIBERO-Plus and real-robot tasks (Experiments, "Experimental Setup" and
"Performance on Real-World Tasks").

What is here, top to bottom (the robot and the objects as MJCF are scene.py's):
  * the four tasks, mirroring the paper's real-world set (Gear/Battery ->
    `insert`, the long-horizon Block/Laboratory -> `tower`, a three-block tower
    built in a named order, RoboCasa's drawers -> `drawer`, language-grounded
    pick-and-place -> `pick_place`); every success check rejects near misses
    (tests/test_success_checks.py places them through the free joints and settles them);
  * perturbations, the LIBERO-Plus analog (Table 2);
  * `XArmEnv`, a gymnasium env (10 Hz delta end-effector control solved by
    damped-least-squares IK; base + wrist cameras; manipulator masks from the
    segmentation renderer, the simulator's stand-in for SAM 2), with snapshots of
    its state for look-aheads;
  * the seed ranges (demos, validation, test) and how far held-out layouts lie
    from the demos' (`python xarm_env.py --layouts`).

The scripted experts and their demos are in experts.py, the egocentric stand-in in
egocentric.py.
"""
import argparse
import json
import math
import os
import string
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")  # headless software rendering: no display, no OSMesa here

import gymnasium as gym
import mujoco
import numpy as np

import scene

# ----------------------------------------------------------------------------
# Constants: control, cameras, tasks
# ----------------------------------------------------------------------------
CONTROL_HZ = 10
SUBSTEPS = int(round(1.0 / (CONTROL_HZ * scene.PHYSICS_DT)))  # 50 physics steps per action
MAX_DPOS = 0.02  # m per step for |dx|=1  (0.2 m/s)
MAX_DYAW = 0.15  # rad per step for |dyaw|=1
WORKSPACE_LO = np.array([0.20, -0.35, 0.012])  # tool centre point bounds (m)
WORKSPACE_HI = np.array([0.70, 0.35, 0.45])
IMAGE_SIZE = 64
CAMERAS = ("base", "wrist")
# tcp xyz (3), yaw (1), gripper opening (1), joints (7), and the commanded pose the
# controller tracks: target xyz (3), target yaw (1), gripper command (1). A real
# xArm reports both; the experts act on the commanded pose, so it must be observed.
STATE_DIM = 17
STATE_COMMAND_POSE = slice(12, 16)  # target xyz, target yaw: where the executed actions have put the command
STATE_GRIPPER_COMMAND = 16
ACTION_DIM = 5  # dx, dy, dz, dyaw, gripper

TASKS = ("pick_place", "tower", "drawer", "insert")
MAX_STEPS = {"pick_place": 100, "tower": 160, "drawer": 80, "insert": 160}  # 1.7-2.7x the longest demo (noise and fumbles included)
FUMBLE = 0.3  # probability that a demo of FUMBLE_TASKS starts with a missed first grasp (Expert._plan_fumble)
# Tasks whose first grasp can be fumbled. Not the drawer: with its handle 4 cm off the
# front, a grasp beside it pushed the arm into the cabinet instead of missing (not
# tried again since the handle stands 6 cm off).
FUMBLE_TASKS = ("pick_place", "tower", "insert")
BENCHMARK_VERSION = 4  # written into info.json; bumped whenever a scene or expert change makes old demos wrong
# Three disjoint seed ranges (a seed fixes a layout): demos from 0; validation from
# EVAL_SEED_OFFSET, where every choice (defaults, calibration, schedules) is made; test
# from TEST_SEED_OFFSET, which only the final tables read.
EVAL_SEED_OFFSET = 1_000_000
TEST_SEED_OFFSET = 3_000_000
SPLIT_SEEDS = {"val": EVAL_SEED_OFFSET, "test": TEST_SEED_OFFSET}
PICK_PLACE_BLOCKS = 2  # the named block and one distractor, colours drawn from scene.COLORS

# Training instructions. `PARAPHRASES` are never used in training: the
# language perturbation draws from them (zero-shot, as LIBERO-Plus).
TEMPLATES = {
    "pick_place": ["put the {color} block on the plate"],
    "tower": ["stack the green block on the red block, then the blue block on the green block"],
    "drawer": ["open the drawer"],
    "insert": ["insert the peg into the hole"],
}
PARAPHRASES = {
    "pick_place": ["place the {color} cube onto the dish", "move the {color} cube to the dish"],
    "tower": ["build a tower with red at the bottom, green in the middle and blue on top"],
    "drawer": ["pull the drawer out", "slide the drawer open"],
    "insert": ["fit the square peg into the socket", "plug the peg into the slot"],
}
PERTURBATIONS = ("camera", "robot", "language", "light", "background", "noise", "layout")


def training_instructions():
    """Every instruction a demo can carry (the templates with each colour), sorted:
    the text the policy's language vocabulary is built from."""
    return sorted({t.format(color=c) for templates in TEMPLATES.values() for t in templates for c in scene.COLORS})


# ----------------------------------------------------------------------------
# The environment
# ----------------------------------------------------------------------------
@dataclass
class Perturbation:
    """One named perturbation and its severity s in [0, 1] (the LIBERO-Plus analog,
    Table 2). Each acts at one point of reset or observation; these methods are the only
    code that reads the name. `prng` is the reset's perturbation stream, drawn from in
    a fixed order (scene, layout, robot, language), so a perturbation changes only what
    it names."""
    name: str = "none"
    severity: float = 1.0

    def edit_scene(self, env, prng):
        """camera: the base camera orbits its target (up to 35 deg azimuth, 12 deg
        elevation); light: intensity, colour and direction; background: table and wall
        colours. Applied on the env's model after reset restored its defaults."""
        m, sev, base = env.model, self.severity, env.scene_defaults
        if self.name == "camera":
            az = prng.choice([-1, 1]) * math.radians(35) * sev
            el = math.radians(12) * sev * prng.choice([-1, 1])
            rel = scene.rot_z(az) @ (scene.BASE_CAM_POS - scene.BASE_CAM_TARGET)
            r_xy, dist = np.linalg.norm(rel[:2]), np.linalg.norm(rel)
            elev = math.atan2(rel[2], r_xy) + el
            rel = np.array([rel[0] / r_xy * dist * math.cos(elev), rel[1] / r_xy * dist * math.cos(elev),
                            dist * math.sin(elev)])
            env.set_camera_pose("base", scene.BASE_CAM_TARGET + rel, scene.BASE_CAM_TARGET)
        elif self.name == "light":
            m.light_diffuse[:] = base["light_diffuse"] * (1 + prng.choice([-0.7, 0.9]) * sev)
            m.light_diffuse[:] *= (1 + 0.4 * sev * prng.uniform(-1, 1, 3))
            m.light_dir[:] = base["light_dir"] + sev * np.array([prng.uniform(-1, 1), -0.6, 0.0])
        elif self.name == "background":
            table, wall = m.geom("table").id, m.geom("wall").id
            m.mat_rgba[m.material("table").id, :3] = np.clip(1.0 + sev * prng.uniform(-0.6, 0.6, 3), 0.2, 1.6)
            m.geom_rgba[wall, :3] = np.clip(base["geom_rgba"][wall, :3] + sev * prng.uniform(-0.6, 0.6, 3), 0, 1)
            m.geom_rgba[table, :3] = np.clip(base["geom_rgba"][table, :3] + sev * prng.uniform(-0.5, 0.3, 3), 0, 1)

    def layout(self, prng):
        """layout: the object region widened by 80% s and shifted 5 s cm sideways.
        Returns (spread factor, (dx, dy) shift in m)."""
        if self.name != "layout":
            return 1.0, np.zeros(2)
        return 1.0 + 0.8 * self.severity, np.array([0.0, prng.choice([-1, 1]) * 0.05 * self.severity])

    def initial_joints(self, q0, prng):
        """robot: the initial joint angles + N(0, 0.25 s) rad, within the joint limits."""
        if self.name != "robot":
            return q0
        return np.clip(q0 + prng.normal(0, 0.25 * self.severity, 7), scene.JOINT_RANGES[:, 0], scene.JOINT_RANGES[:, 1])

    def templates(self, task):
        """language: an instruction paraphrase never used in training."""
        return (PARAPHRASES if self.name == "language" else TEMPLATES)[task]

    def image(self, rgb, rng):
        """noise: Gaussian pixel noise of std 30 s on every camera image."""
        if self.name != "noise":
            return rgb
        return np.clip(rgb + rng.normal(0, 30.0 * self.severity, rgb.shape), 0, 255).astype(np.uint8)


class XArmEnv(gym.Env):
    """xArm7 tabletop task with delta end-effector control at 10 Hz.

    action: [dx, dy, dz, dyaw, gripper] in [-1, 1]; translations scale to
    MAX_DPOS m, yaw to MAX_DYAW rad per step; gripper is absolute (-1 open,
    +1 closed). Observation: dict with `base` and `wrist` uint8 images,
    `state` (tcp xyz, yaw, gripper opening in m, 7 joints, commanded xyz, yaw and gripper) and `instruction`.
    """
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(self, task="pick_place", image_size=IMAGE_SIZE, render_mode=None,
                 perturbation="none", severity=1.0, max_steps=None, masks=True):
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
        if perturbation not in ("none",) + PERTURBATIONS:
            raise ValueError(f"unknown perturbation {perturbation!r}; choose from none, {', '.join(PERTURBATIONS)}")
        if not 0.0 <= severity <= 1.0:
            raise ValueError(f"perturbation severity must be in [0, 1], got {severity}")
        self.task, self.image_size, self.render_mode = task, image_size, render_mode
        self.render_masks = masks  # render info["masks"] (a second, segmentation pass per camera); rollouts need none
        self.render_seconds = 0.0  # wall time spent rendering observations, for evaluate.py's time budget
        self.perturbation = Perturbation(perturbation, severity)
        self.max_steps = max_steps or MAX_STEPS[task]
        self.model = mujoco.MjModel.from_xml_string(scene.build_xml(task))
        self.data = mujoco.MjData(self.model)
        self._ik_data = mujoco.MjData(self.model)  # scratch for IK, never stepped
        m = self.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(f"joint{i}").id] for i in range(1, 8)])
        self._arm_dadr = np.array([m.jnt_dofadr[m.joint(f"joint{i}").id] for i in range(1, 8)])
        self._finger_qadr = [m.jnt_qposadr[m.joint(n).id] for n in ("left_finger", "right_finger")]
        self._tcp = m.site("tcp").id
        robot_bodies = {i for i in range(m.nbody) if is_descendant(m, i, m.body("robot").id)}
        self.robot_geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies])
        finger_bodies = {m.body("left_finger").id, m.body("right_finger").id}
        self._finger_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in finger_bodies}
        self._cam_ids = {c: m.camera(c).id for c in CAMERAS}
        self._defaults = {"cam_pos": m.cam_pos.copy(), "cam_quat": m.cam_quat.copy(),
                          "light_diffuse": m.light_diffuse.copy(), "light_dir": m.light_dir.copy(),
                          "geom_rgba": m.geom_rgba.copy(), "mat_rgba": m.mat_rgba.copy()}
        self._renderer = None
        # R_home: the tool orientation at the home pose; targets are Rz(yaw) @ R_home.
        self._R_home = scene.forward_kinematics(scene.HOME_Q)[1]
        # Direction the fingers close along, at yaw 0 (world xy): used by experts.
        self.closing_axis_angle = math.atan2(self._R_home[1, 1], self._R_home[0, 1])
        s = self.image_size
        charset = string.ascii_letters + string.digits + " ,.:'-"
        self.observation_space = gym.spaces.Dict({
            "base": gym.spaces.Box(0, 255, (s, s, 3), np.uint8),
            "wrist": gym.spaces.Box(0, 255, (s, s, 3), np.uint8),
            "state": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
            "instruction": gym.spaces.Text(max_length=200, min_length=1, charset=charset),
        })
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.instruction, self.target_color = "", None

    # ---------------- reset: layout, perturbations, robot ----------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        # The layout uses the env's own RNG; perturbations use a separate stream,
        # so a perturbation changes only what it names.
        layout_rng = self.np_random
        prng = np.random.default_rng(None if seed is None else seed + 7919)
        for k, v in self._defaults.items():  # undo the last reset's scene perturbation
            getattr(m, k)[:] = v
        self.perturbation.edit_scene(self, prng)
        self._place_objects(layout_rng, *self.perturbation.layout(prng))
        q0 = self.perturbation.initial_joints(scene.HOME_Q.copy(), prng)
        d.qpos[self._arm_qadr] = q0
        d.ctrl[:7] = q0
        d.ctrl[7:9] = scene.FINGER_STROKE
        d.qpos[self._finger_qadr] = scene.FINGER_STROKE
        mujoco.mj_forward(m, d)
        self._q_target = q0.copy()
        self._target_pos = np.clip(d.site_xpos[self._tcp].copy(), WORKSPACE_LO, WORKSPACE_HI)
        self._target_yaw = self.tcp_yaw
        self._gripper_cmd = -1.0
        self._steps = 0
        self._noise_rng = np.random.default_rng(None if seed is None else seed + 104729)
        templates = self.perturbation.templates(self.task)
        self.instruction = templates[int(prng.integers(len(templates)))].format(color=self.target_color or "")
        obs = self._observe()
        return obs, self._info()

    def _place_objects(self, rng, spread, shift):
        m, d = self.model, self.data

        def sample(n, min_dist, lo=(0.36, -0.18), hi=(0.54, 0.18)):
            lo, hi = np.array(lo), np.array(hi)
            c, half = (lo + hi) / 2 + shift, (hi - lo) / 2 * spread
            for _ in range(1000):
                pts = c + rng.uniform(-half, half, (n, 2))
                if all(np.linalg.norm(pts[i] - pts[j]) >= min_dist for i in range(n) for j in range(i)):
                    return pts
            raise RuntimeError("could not place objects")

        def set_free(body, xy, z, yaw):
            adr = m.jnt_qposadr[m.body_jntadr[m.body(body).id]]
            d.qpos[adr:adr + 3] = (xy[0], xy[1], z)
            d.qpos[adr + 3:adr + 7] = scene.yaw_quat(yaw)

        self.target_color = None
        if self.task == "pick_place":
            colors = list(scene.COLORS)
            chosen = [colors[i] for i in rng.permutation(len(colors))[:PICK_PLACE_BLOCKS]]
            self.target_color = chosen[0]  # the others are distractors
            pts = sample(PICK_PLACE_BLOCKS + 1, 0.11)
            for c in colors:  # unused colours are parked off the table, out of view
                set_free(f"block_{c}", (0.0, 1.5 + colors.index(c) * 0.1), scene.BLOCK_HALF, 0.0)
            for c, p in zip(chosen, pts[:-1]):
                set_free(f"block_{c}", p, scene.BLOCK_HALF, rng.uniform(-scene.OBJECT_YAW, scene.OBJECT_YAW))
            m.body_pos[m.body("plate").id][:2] = pts[-1]
        elif self.task == "tower":
            for c, p in zip(scene.TOWER, sample(len(scene.TOWER), 0.11)):
                set_free(f"block_{c}", p, scene.BLOCK_HALF, rng.uniform(-scene.OBJECT_YAW, scene.OBJECT_YAW))
        elif self.task == "drawer":
            # x and yaw as well as y: without yaw, 200 demos covered the cabinet's 6 x 24 cm
            # at about 1 cm spacing and a held-out layout was nearly a training one.
            cab = m.body("cabinet").id
            x = scene.CABINET_XY[0] + rng.uniform(-scene.CABINET_RANGE[0], scene.CABINET_RANGE[0])
            y = shift[1] + scene.CABINET_XY[1] + rng.uniform(-scene.CABINET_RANGE[1], scene.CABINET_RANGE[1]) * spread
            m.body_pos[cab][:2] = (x, y)
            m.body_quat[cab] = scene.yaw_quat(rng.uniform(-scene.CABINET_YAW, scene.CABINET_YAW))
        elif self.task == "insert":
            pts = sample(2, 0.14)
            set_free("peg", pts[0], scene.PEG_HALF, rng.uniform(-scene.OBJECT_YAW, scene.OBJECT_YAW))
            m.body_pos[m.body("fixture").id][:2] = pts[1]
        mujoco.mj_forward(m, d)

    def set_camera_pose(self, camera, pos, target):
        right, up, f = scene.xyaxes(pos, target)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.stack([right, up, -f], axis=1).ravel())
        cid = self._cam_ids[camera]
        self.model.cam_pos[cid], self.model.cam_quat[cid] = pos, quat

    # ---------------- control ----------------
    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},) [dx, dy, dz, dyaw, gripper], got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action}")
        unstable = self.advance(action)
        self._steps += 1
        success = (not unstable) and self.is_success()
        obs = self._observe()  # first: the masks in info belong to this observation
        info = self._info(success)
        info["unstable"] = unstable
        truncated = self._steps >= self.max_steps
        return obs, float(success), bool(success or unstable), bool(truncated), info

    def advance(self, action):
        """Apply one control step's action to the simulator (no observation, no step
        count). Returns whether the physics went unstable (then a finite state is restored)."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._target_pos = np.clip(self._target_pos + action[:3] * MAX_DPOS, WORKSPACE_LO, WORKSPACE_HI)
        self._target_yaw = float(np.clip(self._target_yaw + action[3] * MAX_DYAW, -math.pi, math.pi))
        self._gripper_cmd = float(action[4])
        self._q_target = self.solve_ik(self._target_pos, self._target_yaw, self._q_target)
        d = self.data
        d.ctrl[:7] = self._q_target
        d.ctrl[7:9] = scene.FINGER_STROKE * (1.0 - self._gripper_cmd) / 2.0
        mujoco.mj_step(self.model, d, nstep=SUBSTEPS)
        unstable = not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
        if unstable:  # keep rendering possible: restore a finite state, report failure
            mujoco.mj_resetData(self.model, d)
            mujoco.mj_forward(self.model, d)
        return unstable

    def snapshot(self):
        """The simulator's and the controller's state, for restore() (expert_future's look-ahead)."""
        sim = mujoco.MjData(self.model)
        mujoco.mj_copyData(sim, self.model, self.data)  # all of it: after mj_step the kinematics lag qpos by a substep
        return sim, self._q_target.copy(), self._target_pos.copy(), self._target_yaw, self._gripper_cmd

    def restore(self, snap):
        sim, q, pos, self._target_yaw, self._gripper_cmd = snap
        self._q_target, self._target_pos = q.copy(), pos.copy()
        mujoco.mj_copyData(self.data, self.model, sim)

    def camera_image(self, camera):
        """One camera's current RGB frame (H, W, 3) uint8, as rendered (no image perturbation)."""
        return self._render_camera(camera, masks=False)[0]

    def solve_ik(self, pos, yaw, q_init, iters=8, damping=0.03):
        """Damped-least-squares IK on the TCP position and orientation Rz(yaw) R_home,
        with a null-space pull toward the home posture; joint limits respected."""
        m, d = self.model, self._ik_data
        R_t = scene.rot_z(yaw) @ self._R_home
        q = q_init.copy()
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iters):
            d.qpos[self._arm_qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            R = d.site_xmat[self._tcp].reshape(3, 3)
            e_pos = pos - d.site_xpos[self._tcp]
            e_rot = 0.5 * (np.cross(R[:, 0], R_t[:, 0]) + np.cross(R[:, 1], R_t[:, 1]) + np.cross(R[:, 2], R_t[:, 2]))
            err = np.concatenate([e_pos, e_rot])
            if np.linalg.norm(e_pos) < 1e-5 and np.linalg.norm(e_rot) < 1e-4:
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, self._tcp)
            J = np.vstack([jacp[:, self._arm_dadr], jacr[:, self._arm_dadr]])
            JJt = J @ J.T + damping ** 2 * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, err)
            null = np.eye(7) - J.T @ np.linalg.solve(JJt, J)
            dq += null @ (0.1 * (scene.HOME_Q - q))
            q = np.clip(q + dq, scene.JOINT_RANGES[:, 0], scene.JOINT_RANGES[:, 1])
        return q

    # ---------------- observation ----------------
    # What the state shows, and what the experts read (never the private fields).
    @property
    def scene_defaults(self):
        """The model's unperturbed camera, light and colour arrays, restored at every reset."""
        return self._defaults

    @property
    def tcp_pos(self):
        """Measured tool centre point (3,) m."""
        return self.data.site_xpos[self._tcp].copy()

    @property
    def tcp_yaw(self):
        """Measured gripper yaw (rad) relative to the home orientation."""
        R = self.data.site_xmat[self._tcp].reshape(3, 3) @ self._R_home.T
        return math.atan2(R[1, 0], R[0, 0])

    @property
    def gripper_opening(self):
        """Finger travel summed over both fingers (m): 0 closed, 2 x scene.FINGER_STROKE open."""
        return float(self.data.qpos[self._finger_qadr].sum())

    @property
    def target_pos(self):
        """The commanded TCP position the controller tracks (3,) m."""
        return self._target_pos.copy()

    @property
    def target_yaw(self):
        """The commanded yaw (rad)."""
        return self._target_yaw

    @property
    def gripper_command(self):
        """The last gripper command: -1 open ... 1 closed."""
        return self._gripper_cmd

    def state(self):
        return np.concatenate([self.tcp_pos, [self.tcp_yaw, self.gripper_opening], self.data.qpos[self._arm_qadr],
                               self.target_pos, [self.target_yaw, self.gripper_command]]).astype(np.float32)

    def _render_camera(self, cam, masks=True):
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.image_size, self.image_size)
        r = self._renderer
        r.update_scene(self.data, camera=self._cam_ids[cam])
        rgb = r.render().copy()
        if not masks:
            return rgb, None
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        mask = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], self.robot_geoms)
        return rgb, mask

    def _observe(self):
        t0 = time.perf_counter()
        obs, self._masks = {}, {}
        for cam in CAMERAS:
            rgb, mask = self._render_camera(cam, self.render_masks)
            obs[cam] = self.perturbation.image(rgb, self._noise_rng)
            if mask is not None:
                self._masks[cam] = mask
        self.render_seconds += time.perf_counter() - t0
        obs["state"] = self.state()
        obs["instruction"] = self.instruction
        return obs

    def _info(self, success=None):
        return {"is_success": self.is_success() if success is None else success, "masks": dict(self._masks),
                "task": self.task}

    def render(self):
        if self.render_mode == "rgb_array":
            return self._render_camera("base")[0]
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---------------- privileged state and success ----------------
    def body_pose(self, name):
        b = self.model.body(name).id
        return self.data.xpos[b].copy(), scene.quat_yaw(self.data.xquat[b])

    def _touching_fingers(self, body):
        bid = self.model.body(body).id
        for c in self.data.contact[:self.data.ncon]:
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if a in self._finger_geoms and self.model.geom_bodyid[b] == bid:
                    return True
        return False

    def holds(self, body):
        """The gripper is commanded closed and a finger touches `body` (privileged)."""
        return bool(self.gripper_command > 0 and self._touching_fingers(body))

    def _resting(self, body, max_tilt=math.radians(18), cube=True):
        """Still (linear and angular), flat within `max_tilt` and released: a held,
        falling or tilted object is not placed. A cube is flat on any face; otherwise
        the body's own z axis must stand vertical."""
        bid = self.model.body(body).id
        vel = np.zeros(6)  # (angular, linear) in the world frame
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, bid, vel, 0)
        axes_z = np.abs(self.data.xmat[bid].reshape(3, 3)[2])  # each body axis's vertical component
        upright = (axes_z.max() if cube else axes_z[2]) > math.cos(max_tilt)
        still = np.linalg.norm(vel[3:]) < 0.05 and np.linalg.norm(vel[:3]) < 0.5
        return bool(still and upright and not self._touching_fingers(body))

    def _on(self, upper, lower):
        """Block `upper` sits on block `lower`: its centre over `lower`'s top face, one block higher."""
        (u, _), (l, _) = self.body_pose(f"block_{upper}"), self.body_pose(f"block_{lower}")
        return bool(np.linalg.norm(u[:2] - l[:2]) < scene.BLOCK_HALF and abs(u[2] - l[2] - 2 * scene.BLOCK_HALF) < 0.006)

    def layout_vector(self):
        """The reset's layout as one vector in metres, for measuring how new a held-out
        layout is: each object's xy and its turn times a lever arm (a block's or the
        peg's half-diagonal; the cabinet's 16 cm to its handle), modulo its symmetry.
        pick_place lists the named block, the distractor, then the plate (colours apart)."""
        m = self.model
        cube = lambda b: [*self.body_pose(b)[0][:2], scene.CUBE_LEVER * scene.wrap_angle(self.body_pose(b)[1], math.pi / 2)]
        if self.task == "pick_place":
            others = [c for c in scene.COLORS if c != self.target_color and self.body_pose(f"block_{c}")[0][1] < 1.0]
            v = cube(f"block_{self.target_color}") + sum((cube(f"block_{c}") for c in others), [])
            v += list(m.body_pos[m.body("plate").id][:2])
        elif self.task == "tower":
            v = sum((cube(f"block_{c}") for c in scene.TOWER), [])
        elif self.task == "drawer":
            cab = m.body("cabinet").id
            v = [*m.body_pos[cab][:2], scene.CABINET_LEVER * scene.quat_yaw(m.body_quat[cab])]
        else:
            v = cube("peg") + list(m.body_pos[m.body("fixture").id][:2])
        return np.array(v)

    def tower_stage(self):
        """How many of the tower's placements stand (0, 1 or 2), counted from the bottom:
        what a policy reads from the images to know which transfer comes next."""
        if self.body_pose(f"block_{scene.TOWER[0]}")[0][2] > scene.BLOCK_HALF + 0.005:
            return 0
        n = 0
        while n + 1 < len(scene.TOWER) and self._on(scene.TOWER[n + 1], scene.TOWER[n]):
            n += 1
        return n

    def grasp_target(self):
        """Where the task's next grasp belongs (privileged; for diagnostics): the
        named block, the tower's next block, the peg or the drawer handle. (3,) m."""
        if self.task == "drawer":
            return self.data.geom_xpos[self.model.geom("handle").id].copy()
        if self.task == "tower":
            return self.body_pose(f"block_{scene.TOWER[min(self.tower_stage() + 1, len(scene.TOWER) - 1)]}")[0]
        body = {"pick_place": f"block_{self.target_color}", "insert": "peg"}[self.task]
        return self.body_pose(body)[0]

    def is_success(self):
        if self.task == "pick_place":
            # Resting on the plate's top: 4 mm of height tolerance, half the plate's thickness,
            # so a block on the table beside the plate (8 mm lower) never passes.
            b = f"block_{self.target_color}"
            p, _ = self.body_pose(b)
            plate = self.model.body_pos[self.model.body("plate").id]
            return bool(np.linalg.norm(p[:2] - plate[:2]) < 0.05 and abs(p[2] - scene.PLATE_TOP - scene.BLOCK_HALF) < 0.004
                        and self._resting(b))
        if self.task == "tower":
            # Both placements stand, in the named order, and every block rests released.
            return bool(self.tower_stage() == len(scene.TOWER) - 1 and all(self._resting(f"block_{c}") for c in scene.TOWER))
        if self.task == "drawer":
            return bool(self.data.qpos[self.model.jnt_qposadr[self.model.joint("drawer").id]] > 0.10)
        if self.task == "insert":
            # In the hole (within 8 mm of its axis, its bottom 8 mm below the walls' top),
            # upright within 10 deg, faces aligned with the hole's within 15 deg, still and
            # released. Lying across the fixture, a peg's centre is as low and as central.
            p, yaw = self.body_pose("peg")
            hole = self.model.body_pos[self.model.body("fixture").id]
            return bool(np.linalg.norm(p[:2] - hole[:2]) < 0.008 and p[2] - scene.PEG_HALF < 2 * scene.WALL_HALF - 0.008
                        and abs(scene.wrap_angle(yaw, math.pi / 2)) < math.radians(15)
                        and self._resting("peg", max_tilt=math.radians(10), cube=False))
        return False


def is_descendant(m, body, ancestor):
    while body != 0:
        if body == ancestor:
            return True
        body = m.body_parentid[body]
    return ancestor == 0


def parse_tasks(spec):
    """'pick_place,drawer' -> ['pick_place', 'drawer']; an unknown name raises ValueError, naming it."""
    tasks = [t for t in spec.split(",") if t]
    for t in tasks:
        if t not in TASKS:
            raise ValueError(f"unknown task {t!r}; choose from {', '.join(TASKS)}")
    return tasks


def make_env(task, **options):
    """Build one task's env: make_env("tower", perturbation="camera", severity=0.5)."""
    return XArmEnv(task=task, **options)


for _t in TASKS:
    gym.register(id=f"XArm7-{_t}-v0", entry_point="xarm_env:XArmEnv", kwargs={"task": _t})


# ----------------------------------------------------------------------------
# Command line: --layouts
# ----------------------------------------------------------------------------
def layout_distances(tasks=TASKS, train=200, held_out=50, split="test"):
    """Per task, the median distance (m) from a held-out layout (seeds of `split`) to its
    nearest training layout (demo seeds 0..train-1: the demos' own, but for the 1-3% whose
    expert failed and was skipped), and the same within the training set (each demo
    layout to its nearest other one) for scale."""
    out = {}
    for task in tasks:
        env = make_env(task, masks=False)
        vec = lambda s: (env.reset(seed=s), env.layout_vector())[1]
        tr = np.stack([vec(s) for s in range(train)])
        te = np.stack([vec(SPLIT_SEEDS[split] + s) for s in range(held_out)])
        env.close()
        d_te = np.linalg.norm(te[:, None] - tr[None], axis=-1).min(1)
        d_tr = np.linalg.norm(tr[:, None] - tr[None], axis=-1) + np.diag(np.full(train, np.inf))
        out[task] = {"held_out_to_train": float(np.median(d_te)), "train_to_train": float(np.median(d_tr.min(1))),
                     "dims": int(tr.shape[1])}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--layouts", action="store_true",
                   help="median distance from a test layout to its nearest training layout, per task")
    p.add_argument("--episodes", type=int, default=50, help="test layouts per task")
    p.add_argument("--train", type=int, default=200, help="demo layouts per task (seeds from 0)")
    p.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    try:
        tasks = parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    if not a.layouts:
        p.error("choose --layouts (experts: python experts.py --check; demos: python experts.py --collect)")
    res = layout_distances(tasks, train=a.train, held_out=a.episodes)
    print(f"{'task':<12}{'test -> nearest demo':>22}{'demo -> nearest demo':>22}")
    for t, r in res.items():
        print(f"{t:<12}{100 * r['held_out_to_train']:>19.1f} cm{100 * r['train_to_train']:>19.1f} cm")
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    sys.exit(main())
