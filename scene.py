"""The xArm7 tabletop scene in MJCF, the stand-in for the paper's robot set-ups
(Experiments, "Experimental Setup"): a UFACTORY xArm7 with a parallel gripper built from
primitive geoms on the real robot's kinematic chain, joint limits and servo gains
(`forward_kinematics(q)` is the same chain in numpy), and the objects of the four tasks.
`build_xml(task)` is the whole model; xarm_env.py sets poses at reset and steps it.
"""
import math

import numpy as np

PHYSICS_DT = 0.002  # s per physics step (the MJCF's timestep)

# ----------------------------------------------------------------------------
# The robot and the blocks' colours
# ----------------------------------------------------------------------------
FINGER_STROKE = 0.043  # m per finger: 86 mm total, as the real xArm gripper
HOME_Q = np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0])  # rad; below, the real xArm7's joint limits
JOINT_RANGES = np.array([
    [-6.28319, 6.28319], [-2.059, 2.0944], [-6.28319, 6.28319], [-0.19198, 3.927],
    [-6.28319, 6.28319], [-1.69297, 3.14159], [-6.28319, 6.28319]])
COLORS = {"red": (0.85, 0.15, 0.12), "green": (0.15, 0.7, 0.2),
          "blue": (0.15, 0.3, 0.85), "yellow": (0.9, 0.8, 0.1)}


# ----------------------------------------------------------------------------
# Kinematics of the real xArm7 (the chain of MuJoCo Menagerie's xarm7 model)
# ----------------------------------------------------------------------------
def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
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
        R = R @ rot_x(math.radians(rx_deg)) @ rot_z(qi)
    R = R @ rot_z(math.pi)  # gripper base: 180 deg about z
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
    raise ValueError(f"no objects for task {task!r}")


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
