"""A MuJoCo xArm7 tabletop benchmark: the stand-in for the paper's RoboCasa,
LIBERO-Plus and real-robot tasks (Experiments, "Experimental Setup" and
"Performance on Real-World Tasks").

What is here, top to bottom:
  * the robot: a UFACTORY xArm7 with a parallel gripper, built from primitive
    geoms on the real robot's kinematic chain, joint limits and servo gains;
    `forward_kinematics(q)` is the same chain in numpy;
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

# ----------------------------------------------------------------------------
# Constants: control, cameras, tasks
# ----------------------------------------------------------------------------
CONTROL_HZ = 10
PHYSICS_DT = 0.002
SUBSTEPS = int(round(1.0 / (CONTROL_HZ * PHYSICS_DT)))  # 50 physics steps per action
MAX_DPOS = 0.02  # m per step for |dx|=1  (0.2 m/s)
MAX_DYAW = 0.15  # rad per step for |dyaw|=1
FINGER_STROKE = 0.043  # m per finger: 86 mm total, as the real xArm gripper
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

HOME_Q = np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0])
JOINT_RANGES = np.array([
    [-6.28319, 6.28319], [-2.059, 2.0944], [-6.28319, 6.28319], [-0.19198, 3.927],
    [-6.28319, 6.28319], [-1.69297, 3.14159], [-6.28319, 6.28319]])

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
PICK_PLACE_BLOCKS = 2  # the named block and one distractor, colours drawn from COLORS
COLORS = {"red": (0.85, 0.15, 0.12), "green": (0.15, 0.7, 0.2),
          "blue": (0.15, 0.3, 0.85), "yellow": (0.9, 0.8, 0.1)}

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
    return sorted({t.format(color=c) for templates in TEMPLATES.values() for t in templates for c in COLORS})


# ----------------------------------------------------------------------------
# Kinematics of the real xArm7 (the chain of MuJoCo Menagerie's xarm7 model)
# ----------------------------------------------------------------------------
def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# (translation in parent frame, fixed rotation about x in degrees) for link1..link7
XARM7_CHAIN = [
    ((0.0, 0.0, 0.267), 0), ((0.0, 0.0, 0.0), -90), ((0.0, -0.293, 0.0), 90),
    ((0.0525, 0.0, 0.0), 90), ((0.0775, -0.3425, 0.0), 90), ((0.0, 0.0, 0.0), 90),
    ((0.076, 0.097, 0.0), -90)]
TCP_OFFSET = 0.172  # tool centre point along the gripper base's z axis


def forward_kinematics(q):
    """Tool-centre-point (position[3], rotation[3x3]) in the base mounting frame."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (7,):
        raise ValueError(f"forward_kinematics expects 7 joint angles, got shape {q.shape}")
    R, p = np.eye(3), np.zeros(3)
    for (t, rx_deg), qi in zip(XARM7_CHAIN, q):
        p = p + R @ np.array(t)
        R = R @ _rx(math.radians(rx_deg)) @ _rz(qi)
    R = R @ _rz(math.pi)  # gripper base: 180 deg about z
    return p + R @ np.array([0.0, 0.0, TCP_OFFSET]), R


# ----------------------------------------------------------------------------
# The scene in MJCF
# ----------------------------------------------------------------------------
def xyaxes(pos, target, up=(0, 0, 1)):
    """MuJoCo camera axes (x right, y up; it looks along -z) for a look-at."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, f)
    return right, cam_up, f


def fmt_vec(v):
    return " ".join(f"{x:.6g}" for x in np.ravel(v))


# The base camera looks down on the object region from the robot's right front, so
# that a 5 cm block is 8-10 px wide at 64x64 (a low side view left 4 cm blocks 4-5 px).
BASE_CAM_POS = np.array([0.62, -0.42, 0.52])
BASE_CAM_TARGET = np.array([0.46, 0.0, 0.04])
BASE_CAM_FOVY = 40
BLOCK_HALF = 0.025  # half the edge of the 5 cm blocks (pick_place, tower)
TOWER = ("red", "green", "blue")  # the tower's blocks, bottom to top: the order its instruction names
PLATE_TOP = 0.008
PEG_HALF = 0.025   # half the height of the 5 cm peg (insert): short, so a brush does not tip it
WALL_HALF = 0.01   # half the height of the insert fixture's walls
OBJECT_YAW = math.pi / 8  # blocks and the peg start turned by up to +-22.5 deg
CUBE_LEVER = math.sqrt(2) * BLOCK_HALF  # m a block's corner moves per rad of turn (layout distances)
CABINET_LEVER = 0.16  # m from the cabinet's centre to its handle (layout distances)
CABINET_XY = (0.62, 0.0)  # the drawer's cabinet: centre of its region (m),
CABINET_RANGE = (0.06, 0.15)  # its half-widths in x and y (m),
CABINET_YAW = math.radians(30)  # and its turn about z: +-30 deg, the opening still toward the robot


def _robot_xml():
    # Link geoms are capsules between successive joint origins; only the hand
    # collides with the world (contype 2), the arm itself is visual + mask.
    arm = 'class="arm"'
    xml = f"""
    <body name="link_base" pos="0 0 0">
      <geom {arm} type="cylinder" size="0.06 0.06" pos="0 0 0.06"/>
      <geom {arm} type="cylinder" size="0.05 0.075" pos="0 0 0.195"/>
      <body name="link1" pos="0 0 0.267">
        <joint name="joint1" class="size1" range="-6.28319 6.28319"/>
        <geom {arm} type="cylinder" size="0.05 0.04"/>
        <body name="link2" quat="1 -1 0 0">
          <joint name="joint2" class="size1" range="-2.059 2.0944"/>
          <geom {arm} type="capsule" size="0.045" fromto="0 0 0 0 -0.293 0"/>
          <body name="link3" pos="0 -0.293 0" quat="1 1 0 0">
            <joint name="joint3" class="size2" range="-6.28319 6.28319"/>
            <geom {arm} type="capsule" size="0.042" fromto="0 0 0 0.0525 0 0"/>
            <body name="link4" pos="0.0525 0 0" quat="1 1 0 0">
              <joint name="joint4" class="size2" range="-0.19198 3.927"/>
              <geom {arm} type="capsule" size="0.04" fromto="0 0 0 0.0775 -0.3425 0"/>
              <body name="link5" pos="0.0775 -0.3425 0" quat="1 1 0 0">
                <joint name="joint5" class="size2" range="-6.28319 6.28319"/>
                <geom {arm} type="cylinder" size="0.038 0.03"/>
                <body name="link6" quat="1 1 0 0">
                  <joint name="joint6" class="size3" range="-1.69297 3.14159"/>
                  <geom {arm} type="capsule" size="0.036" fromto="0 0 0 0.076 0.097 0"/>
                  <body name="link7" pos="0.076 0.097 0" quat="1 -1 0 0">
                    <joint name="joint7" class="size3" range="-6.28319 6.28319"/>
                    <geom {arm} type="cylinder" size="0.035 0.02"/>
                    <body name="gripper_base" quat="0 0 0 1">
                      <geom class="hand" type="box" size="0.03 0.065 0.03" pos="0 0 0.08"/>
                      <geom class="hand" type="cylinder" size="0.035 0.025" pos="0 0 0.025"/>
                      <camera name="wrist" pos="-0.075 0 0.07" xyaxes="{_wrist_xyaxes()}" fovy="75"/>
                      <site name="tcp" pos="0 0 {TCP_OFFSET}" size="0.004" rgba="1 0 0 0"/>
                      <body name="left_finger" pos="0 0.006 0">
                        <joint name="left_finger" type="slide" axis="0 1 0" range="0 {FINGER_STROKE}"
                               damping="5" armature="0.01"/>
                        <geom class="hand" type="box" size="0.012 0.004 0.03" pos="0 0.002 0.13"/>
                        <geom class="pad" type="box" size="0.011 0.004 0.02" pos="0 0 0.165"/>
                      </body>
                      <body name="right_finger" pos="0 -0.006 0">
                        <joint name="right_finger" type="slide" axis="0 -1 0" range="0 {FINGER_STROKE}"
                               damping="5" armature="0.01"/>
                        <geom class="hand" type="box" size="0.012 0.004 0.03" pos="0 -0.002 0.13"/>
                        <geom class="pad" type="box" size="0.011 0.004 0.02" pos="0 0 0.165"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""
    return xml.replace("<body ", '<body gravcomp="1" ')  # gravity compensation on every link


def _wrist_xyaxes():
    # In the gripper frame, z points out of the tool. Look past the fingers.
    right, up, _ = xyaxes((-0.075, 0, 0.07), (0.0, 0, 0.2), up=(-1, 0, 0))
    return fmt_vec(np.concatenate([right, up]))


def _task_xml(task):
    """Objects for one task. Poses are set at reset, so any value here is a default."""
    h = BLOCK_HALF
    cube = f'type="box" size="{h} {h} {h}" mass="0.05" class="object"'
    if task == "pick_place":
        bodies = "".join(
            f'<body name="block_{c}" pos="0.4 {0.1 * i - 0.15} {h}"><freejoint/>'
            f'<geom name="block_{c}" {cube} rgba="{fmt_vec(rgb)} 1"/></body>'
            for i, (c, rgb) in enumerate(COLORS.items()))
        return bodies + (f'<body name="plate" pos="0.5 0 0"><geom name="plate" type="cylinder" '
                         f'size="0.06 {PLATE_TOP / 2}" pos="0 0 {PLATE_TOP / 2}" rgba="0.92 0.92 0.95 1" class="object"/></body>')
    if task == "tower":
        return "".join(
            f'<body name="block_{c}" pos="0.4 {0.1 * i - 0.1} {h}"><freejoint/>'
            f'<geom name="block_{c}" {cube} rgba="{fmt_vec(COLORS[c])} 1"/></body>'
            for i, c in enumerate(TOWER))
    if task == "drawer":
        # Cabinet opening faces -x (the robot); the drawer slides out along -x. The handle
        # stands 6 cm off the drawer's front: at 4 cm, a policy's approach 10-15 mm too far
        # in landed the outer finger on the cabinet top (most of its failed drawer episodes).
        wall = 'class="object" rgba="0.55 0.4 0.3 1"'
        return f"""
        <body name="cabinet" pos="0.62 0 0">
          <geom {wall} type="box" size="0.1 0.13 0.005" pos="0 0 0.135"/>
          <geom {wall} type="box" size="0.1 0.005 0.07" pos="0 0.125 0.07"/>
          <geom {wall} type="box" size="0.1 0.005 0.07" pos="0 -0.125 0.07"/>
          <geom {wall} type="box" size="0.005 0.13 0.07" pos="0.095 0 0.07"/>
          <body name="drawer" pos="0 0 0">
            <joint name="drawer" type="slide" axis="-1 0 0" range="0 0.16" damping="8" frictionloss="0.3"/>
            <geom class="object" type="box" size="0.09 0.11 0.004" pos="0 0 0.02" rgba="0.7 0.55 0.4 1" mass="0.3"/>
            <geom class="object" type="box" size="0.006 0.12 0.06" pos="-0.1 0 0.07" rgba="0.75 0.6 0.45 1"/>
            <geom class="object" type="box" size="0.09 0.004 0.03" pos="0 0.107 0.05" rgba="0.7 0.55 0.4 1"/>
            <geom class="object" type="box" size="0.09 0.004 0.03" pos="0 -0.107 0.05" rgba="0.7 0.55 0.4 1"/>
            <geom class="object" type="box" size="0.025 0.006 0.006" pos="-0.131 0.045 0.08" rgba="0.2 0.2 0.2 1"/>
            <geom class="object" type="box" size="0.025 0.006 0.006" pos="-0.131 -0.045 0.08" rgba="0.2 0.2 0.2 1"/>
            <geom name="handle" class="object" type="capsule" size="0.008" fromto="-0.16 -0.05 0.08 -0.16 0.05 0.08"
                  rgba="0.15 0.15 0.15 1"/>
          </body>
        </body>"""
    if task == "insert":
        # Square peg 30 mm, 5 cm tall; square hole 38 mm (4 mm clearance per side) in
        # a 2 cm fixture, low enough that the fingers holding the peg pass over it.
        h, t = 0.019, 0.012
        wall = 'class="object" rgba="0.45 0.45 0.5 1"'
        return f"""
        <body name="peg" pos="0.4 -0.1 {PEG_HALF}"><freejoint/>
          <geom name="peg" type="box" size="0.015 0.015 {PEG_HALF}" mass="0.1" class="object" rgba="0.9 0.5 0.1 1"/>
        </body>
        <body name="fixture" pos="0.5 0.1 0">
          <geom {wall} type="box" size="{h + t:.4f} {t / 2:.4f} {WALL_HALF}" pos="0 {h + t / 2:.4f} {WALL_HALF}"/>
          <geom {wall} type="box" size="{h + t:.4f} {t / 2:.4f} {WALL_HALF}" pos="0 {-h - t / 2:.4f} {WALL_HALF}"/>
          <geom {wall} type="box" size="{t / 2:.4f} {h:.4f} {WALL_HALF}" pos="{h + t / 2:.4f} 0 {WALL_HALF}"/>
          <geom {wall} type="box" size="{t / 2:.4f} {h:.4f} {WALL_HALF}" pos="{-h - t / 2:.4f} 0 {WALL_HALF}"/>
        </body>"""
    raise ValueError(f"unknown task {task!r}; choose from {TASKS}")


def build_xml(task):
    """The whole MJCF for one task: robot, table, lights, cameras and objects."""
    right, up, _ = xyaxes(BASE_CAM_POS, BASE_CAM_TARGET)
    return f"""
<mujoco model="xarm7_{task}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{PHYSICS_DT}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="256" offheight="256"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4"/>
  </visual>
  <asset>
    <texture name="table_tex" type="2d" builtin="checker" rgb1="0.62 0.55 0.45" rgb2="0.58 0.51 0.42"
             width="64" height="64"/>
    <material name="table" texture="table_tex" texrepeat="6 6"/>
  </asset>
  <default>
    <default class="arm">
      <joint axis="0 0 1" armature="0.1" frictionloss="1"/>
      <geom contype="0" conaffinity="0" rgba="0.92 0.92 0.92 1" group="1"/>
      <default class="size1"><joint damping="10"/><position kp="1500" kv="150" forcerange="-50 50"/></default>
      <default class="size2"><joint damping="5"/><position kp="1000" kv="100" forcerange="-30 30"/></default>
      <default class="size3"><joint damping="2"/><position kp="800" kv="80" forcerange="-20 20"/></default>
    </default>
    <default class="hand"><geom contype="2" conaffinity="1" rgba="0.3 0.3 0.32 1" group="1"/></default>
    <default class="pad"><geom contype="2" conaffinity="1" friction="1.5 0.02 0.001" condim="4"
                               rgba="0.2 0.2 0.2 1" group="1"/></default>
    <default class="object"><geom contype="1" conaffinity="1" friction="1.0 0.01 0.001" condim="4"/></default>
  </default>
  <worldbody>
    <light name="key" pos="0.4 -0.4 1.4" dir="0 0.3 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="table" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table" class="object"/>
    <geom name="wall" type="box" size="1.2 0.02 0.8" pos="0.4 0.75 0.4" rgba="0.75 0.8 0.85 1"
          contype="0" conaffinity="0"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.8" rgba="0.35 0.35 0.4 1"
          contype="0" conaffinity="0"/>
    <camera name="base" pos="{fmt_vec(BASE_CAM_POS)}" xyaxes="{fmt_vec(np.concatenate([right, up]))}" fovy="{BASE_CAM_FOVY}"/>
    <body name="robot" childclass="arm">
      {_robot_xml()}
    </body>
    {_task_xml(task)}
  </worldbody>
  <contact>
    {'<exclude body1="cabinet" body2="drawer"/>' if task == "drawer" else ""}
  </contact>
  <actuator>
    {"".join(f'<position name="act{i}" joint="joint{i}" class="size{1 if i <= 2 else 2 if i <= 5 else 3}"/>' for i in range(1, 8))}
    <position name="left_finger" joint="left_finger" kp="400" kv="20" forcerange="-12 12"/>
    <position name="right_finger" joint="right_finger" kp="400" kv="20" forcerange="-12 12"/>
  </actuator>
</mujoco>"""


def wrap_angle(a, period=2 * math.pi):
    return (a + period / 2) % period - period / 2


def quat_yaw(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_quat(yaw):
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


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
            rel = _rz(az) @ (BASE_CAM_POS - BASE_CAM_TARGET)
            r_xy, dist = np.linalg.norm(rel[:2]), np.linalg.norm(rel)
            elev = math.atan2(rel[2], r_xy) + el
            rel = np.array([rel[0] / r_xy * dist * math.cos(elev), rel[1] / r_xy * dist * math.cos(elev),
                            dist * math.sin(elev)])
            env.set_camera_pose("base", BASE_CAM_TARGET + rel, BASE_CAM_TARGET)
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
        return np.clip(q0 + prng.normal(0, 0.25 * self.severity, 7), JOINT_RANGES[:, 0], JOINT_RANGES[:, 1])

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
        self.model = mujoco.MjModel.from_xml_string(build_xml(task))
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
        self._R_home = forward_kinematics(HOME_Q)[1]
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
        q0 = self.perturbation.initial_joints(HOME_Q.copy(), prng)
        d.qpos[self._arm_qadr] = q0
        d.ctrl[:7] = q0
        d.ctrl[7:9] = FINGER_STROKE
        d.qpos[self._finger_qadr] = FINGER_STROKE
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
            d.qpos[adr + 3:adr + 7] = yaw_quat(yaw)

        self.target_color = None
        if self.task == "pick_place":
            colors = list(COLORS)
            chosen = [colors[i] for i in rng.permutation(len(colors))[:PICK_PLACE_BLOCKS]]
            self.target_color = chosen[0]  # the others are distractors
            pts = sample(PICK_PLACE_BLOCKS + 1, 0.11)
            for c in colors:  # unused colours are parked off the table, out of view
                set_free(f"block_{c}", (0.0, 1.5 + colors.index(c) * 0.1), BLOCK_HALF, 0.0)
            for c, p in zip(chosen, pts[:-1]):
                set_free(f"block_{c}", p, BLOCK_HALF, rng.uniform(-OBJECT_YAW, OBJECT_YAW))
            m.body_pos[m.body("plate").id][:2] = pts[-1]
        elif self.task == "tower":
            for c, p in zip(TOWER, sample(len(TOWER), 0.11)):
                set_free(f"block_{c}", p, BLOCK_HALF, rng.uniform(-OBJECT_YAW, OBJECT_YAW))
        elif self.task == "drawer":
            # x and yaw as well as y: without yaw, 200 demos covered the cabinet's 6 x 24 cm
            # at about 1 cm spacing and a held-out layout was nearly a training one.
            cab = m.body("cabinet").id
            x = CABINET_XY[0] + rng.uniform(-CABINET_RANGE[0], CABINET_RANGE[0])
            y = shift[1] + CABINET_XY[1] + rng.uniform(-CABINET_RANGE[1], CABINET_RANGE[1]) * spread
            m.body_pos[cab][:2] = (x, y)
            m.body_quat[cab] = yaw_quat(rng.uniform(-CABINET_YAW, CABINET_YAW))
        elif self.task == "insert":
            pts = sample(2, 0.14)
            set_free("peg", pts[0], PEG_HALF, rng.uniform(-OBJECT_YAW, OBJECT_YAW))
            m.body_pos[m.body("fixture").id][:2] = pts[1]
        mujoco.mj_forward(m, d)

    def set_camera_pose(self, camera, pos, target):
        right, up, f = xyaxes(pos, target)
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
        d.ctrl[7:9] = FINGER_STROKE * (1.0 - self._gripper_cmd) / 2.0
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
        R_t = _rz(yaw) @ self._R_home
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
            dq += null @ (0.1 * (HOME_Q - q))
            q = np.clip(q + dq, JOINT_RANGES[:, 0], JOINT_RANGES[:, 1])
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
        """Finger travel summed over both fingers (m): 0 closed, 2 x FINGER_STROKE open."""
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
        return self.data.xpos[b].copy(), quat_yaw(self.data.xquat[b])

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
        return bool(np.linalg.norm(u[:2] - l[:2]) < BLOCK_HALF and abs(u[2] - l[2] - 2 * BLOCK_HALF) < 0.006)

    def layout_vector(self):
        """The reset's layout as one vector in metres, for measuring how new a held-out
        layout is: each object's xy and its turn times a lever arm (a block's or the
        peg's half-diagonal; the cabinet's 16 cm to its handle), modulo its symmetry.
        pick_place lists the named block, the distractor, then the plate (colours apart)."""
        m = self.model
        cube = lambda b: [*self.body_pose(b)[0][:2], CUBE_LEVER * wrap_angle(self.body_pose(b)[1], math.pi / 2)]
        if self.task == "pick_place":
            others = [c for c in COLORS if c != self.target_color and self.body_pose(f"block_{c}")[0][1] < 1.0]
            v = cube(f"block_{self.target_color}") + sum((cube(f"block_{c}") for c in others), [])
            v += list(m.body_pos[m.body("plate").id][:2])
        elif self.task == "tower":
            v = sum((cube(f"block_{c}") for c in TOWER), [])
        elif self.task == "drawer":
            cab = m.body("cabinet").id
            v = [*m.body_pos[cab][:2], CABINET_LEVER * quat_yaw(m.body_quat[cab])]
        else:
            v = cube("peg") + list(m.body_pos[m.body("fixture").id][:2])
        return np.array(v)

    def tower_stage(self):
        """How many of the tower's placements stand (0, 1 or 2), counted from the bottom:
        what a policy reads from the images to know which transfer comes next."""
        if self.body_pose(f"block_{TOWER[0]}")[0][2] > BLOCK_HALF + 0.005:
            return 0
        n = 0
        while n + 1 < len(TOWER) and self._on(TOWER[n + 1], TOWER[n]):
            n += 1
        return n

    def grasp_target(self):
        """Where the task's next grasp belongs (privileged; for diagnostics): the
        named block, the tower's next block, the peg or the drawer handle. (3,) m."""
        if self.task == "drawer":
            return self.data.geom_xpos[self.model.geom("handle").id].copy()
        if self.task == "tower":
            return self.body_pose(f"block_{TOWER[min(self.tower_stage() + 1, len(TOWER) - 1)]}")[0]
        body = {"pick_place": f"block_{self.target_color}", "insert": "peg"}[self.task]
        return self.body_pose(body)[0]

    def is_success(self):
        if self.task == "pick_place":
            # Resting on the plate's top: 4 mm of height tolerance, half the plate's thickness,
            # so a block on the table beside the plate (8 mm lower) never passes.
            b = f"block_{self.target_color}"
            p, _ = self.body_pose(b)
            plate = self.model.body_pos[self.model.body("plate").id]
            return bool(np.linalg.norm(p[:2] - plate[:2]) < 0.05 and abs(p[2] - PLATE_TOP - BLOCK_HALF) < 0.004
                        and self._resting(b))
        if self.task == "tower":
            # Both placements stand, in the named order, and every block rests released.
            return bool(self.tower_stage() == len(TOWER) - 1 and all(self._resting(f"block_{c}") for c in TOWER))
        if self.task == "drawer":
            return bool(self.data.qpos[self.model.jnt_qposadr[self.model.joint("drawer").id]] > 0.10)
        if self.task == "insert":
            # In the hole (within 8 mm of its axis, its bottom 8 mm below the walls' top),
            # upright within 10 deg, faces aligned with the hole's within 15 deg, still and
            # released. Lying across the fixture, a peg's centre is as low and as central.
            p, yaw = self.body_pose("peg")
            hole = self.model.body_pos[self.model.body("fixture").id]
            return bool(np.linalg.norm(p[:2] - hole[:2]) < 0.008 and p[2] - PEG_HALF < 2 * WALL_HALF - 0.008
                        and abs(wrap_angle(yaw, math.pi / 2)) < math.radians(15)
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
