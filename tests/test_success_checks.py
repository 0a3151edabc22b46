"""Every task's success check rejects near misses (benchmark v4).

Each case places the objects through their free joints (or the drawer's slide), lets
physics settle them for one second with the arm at home and the gripper open, and
reads `is_success()` after every step, as an episode would: a near miss must never
fire, and the positive state beside it must. Held states come from the scripted
expert stopped just before it releases.
"""
import math

import mujoco
import numpy as np
import pytest

import experts
import scene
import xarm_env
from scene import BLOCK_HALF, PEG_HALF, PLATE_TOP, TOWER, WALL_HALF

HOLD_OPEN = np.array([0, 0, 0, 0, -1.0], np.float32)


def _quat(yaw=0.0, roll=0.0):
    """Rz(yaw) Rx(roll) as a (w, x, y, z) quaternion."""
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, scene.yaw_quat(yaw), np.array([math.cos(roll / 2), math.sin(roll / 2), 0, 0]))
    return q


def _place(env, body, xyz, yaw=0.0, roll=0.0):
    m, d = env.model, env.data
    j = m.body_jntadr[m.body(body).id]
    qa, va = m.jnt_qposadr[j], m.jnt_dofadr[j]
    d.qpos[qa:qa + 3], d.qpos[qa + 3:qa + 7] = xyz, _quat(yaw, roll)
    d.qvel[va:va + 6] = 0


def settle(env, steps=10):
    """Step with the arm still and the gripper open; returns (fired at any step, at the end)."""
    mujoco.mj_forward(env.model, env.data)
    fired = []
    for _ in range(steps):
        *_, info = env.step(HOLD_OPEN)
        fired.append(info["is_success"])
    return any(fired), fired[-1]


def _scene(task, seed=0):
    env = xarm_env.make_env(task, masks=False)
    env.reset(seed=seed)
    return env


# ---------------- insert ----------------
def _insert_scene():
    env = _scene("insert")
    hole = np.array([0.52, 0.12])
    env.model.body_pos[env.model.body("fixture").id][:2] = hole
    return env, hole


def test_insert_upright_in_the_hole_succeeds():
    env, hole = _insert_scene()
    _place(env, "peg", (*hole, PEG_HALF + 0.002))
    assert settle(env) == (True, True)


def test_insert_peg_on_its_side_across_the_hole_fails():
    """The false success benchmark v3 counted: the peg lying across the fixture, its
    centre over the hole's axis and as low as an inserted one, touching no finger."""
    env, hole = _insert_scene()
    _place(env, "peg", (*hole, 2 * WALL_HALF + 0.015 + 0.002), roll=math.pi / 2)
    fired, _ = settle(env)
    p, _ = env.body_pose("peg")
    legacy = np.linalg.norm(p[:2] - hole) < 0.008 and p[2] - PEG_HALF < 0.012 and not env._touching_fingers("peg")
    assert legacy, "the constructed state is no longer the near miss v3 accepted"
    assert not fired


@pytest.mark.parametrize("where", ["on a wall", "beside the fixture"])
def test_insert_upright_off_the_hole_fails(where):
    env, hole = _insert_scene()
    if where == "on a wall":  # centred over the +y wall's top (the hole's half width 19 mm + half the wall's 12 mm)
        xyz = (hole[0], hole[1] + 0.025, 2 * WALL_HALF + PEG_HALF + 0.002)
    else:
        xyz = (hole[0] + 0.08, hole[1], PEG_HALF + 0.002)
    _place(env, "peg", xyz)
    assert settle(env) == (False, False)


def test_insert_peg_in_the_hole_but_held_fails_until_released():
    env = _scene("insert", seed=xarm_env.EVAL_SEED_OFFSET + 3)
    expert = experts.Expert(env)
    held_in_hole = 0
    for _ in range(env.max_steps):
        a = expert.act()
        *_, info = env.step(a)
        p, _ = env.body_pose("peg")
        hole = env.model.body_pos[env.model.body("fixture").id][:2]
        if env._touching_fingers("peg") and np.linalg.norm(p[:2] - hole) < 0.008 and p[2] - PEG_HALF < 0.012:
            held_in_hole += 1
            assert not info["is_success"]
        if info["is_success"]:
            break
    assert held_in_hole > 0 and info["is_success"]  # it was held in the hole, then released: success


# ---------------- pick_place ----------------
def _plate_scene():
    env = _scene("pick_place", seed=2)
    plate = np.array([0.50, 0.08])
    env.model.body_pos[env.model.body("plate").id][:2] = plate
    named = f"block_{env.target_color}"
    other = next(f"block_{c}" for c in scene.COLORS
                 if c != env.target_color and env.body_pose(f"block_{c}")[0][1] < 1.0)
    _place(env, named, (0.42, -0.15, BLOCK_HALF))
    _place(env, other, (0.50, -0.15, BLOCK_HALF))
    return env, plate, named, other


def test_pick_place_named_block_on_the_plate_succeeds():
    env, plate, named, _ = _plate_scene()
    _place(env, named, (*plate, PLATE_TOP + BLOCK_HALF + 0.002), yaw=0.3)
    assert settle(env) == (True, True)


@pytest.mark.parametrize("case", ["distractor on the plate", "named block beside it", "named block on the rim"])
def test_pick_place_near_misses_fail(case):
    env, plate, named, other = _plate_scene()
    if case == "distractor on the plate":
        _place(env, other, (*plate, PLATE_TOP + BLOCK_HALF + 0.002))
    elif case == "named block beside it":  # on the table, its edge 1 cm from the plate's
        _place(env, named, (plate[0] + 0.06 + BLOCK_HALF + 0.01, plate[1], BLOCK_HALF + 0.002))
    else:  # its centre over the plate's 6 cm rim
        _place(env, named, (plate[0], plate[1] + 0.058, PLATE_TOP + BLOCK_HALF + 0.002))
    assert settle(env) == (False, False)


# ---------------- tower ----------------
BASE_XY = np.array([0.50, -0.12])


def _tower_scene():
    env = _scene("tower")
    for i, c in enumerate(TOWER):  # all on the table, apart
        _place(env, f"block_{c}", (0.40 + 0.1 * i, 0.15, BLOCK_HALF))
    return env


def _stack(env, order, xy=BASE_XY, yaw=0.0):
    for level, c in enumerate(order):
        _place(env, f"block_{c}", (*xy, (2 * level + 1) * BLOCK_HALF + 0.001 * (level + 1)), yaw=yaw)


def test_tower_in_the_named_order_succeeds():
    env = _tower_scene()
    _stack(env, TOWER, yaw=0.2)
    assert settle(env) == (True, True)
    assert env.tower_stage() == 2


def test_tower_a_block_on_another_face_still_counts():
    """A cube is flat on any face: the middle block turned onto its side is a tower."""
    env = _tower_scene()
    _stack(env, TOWER)
    _place(env, f"block_{TOWER[1]}", (*BASE_XY, 3 * BLOCK_HALF + 0.002), roll=math.pi / 2)
    assert settle(env) == (True, True)


@pytest.mark.parametrize("case", ["apart", "all but the last stage", "wrong order", "top and middle swapped",
                                  "the last stage without the first"])
def test_tower_near_misses_fail(case):
    env = _tower_scene()
    bottom, middle, top = TOWER
    if case == "all but the last stage":  # the top block beside the pair
        _stack(env, (bottom, middle))
        _place(env, f"block_{top}", (BASE_XY[0] - 0.09, BASE_XY[1], BLOCK_HALF))
    elif case == "wrong order":
        _stack(env, (top, middle, bottom))
    elif case == "top and middle swapped":
        _stack(env, (bottom, top, middle))
    elif case == "the last stage without the first":  # top on middle, beside the bottom block
        _stack(env, (middle, top))
        _place(env, f"block_{bottom}", (BASE_XY[0] - 0.09, BASE_XY[1], BLOCK_HALF))
    fired, _ = settle(env)
    assert not fired
    assert env.tower_stage() == (1 if case == "all but the last stage" else 0)


def test_tower_top_block_held_fails_until_released():
    """The expert carries the top block over the pair; instead of opening, the gripper
    lowers it onto the middle block and holds it there: a tower in every respect but the
    release, which must not count. Opening then does."""
    env = _scene("tower", seed=xarm_env.EVAL_SEED_OFFSET + 1)
    expert = experts.Expert(env)
    release = len(expert.plan) - 2  # the last placement's opening phase
    for _ in range(env.max_steps):
        a = expert.act()
        if expert.stage >= release:
            break
        env.step(a)
    top = f"block_{TOWER[2]}"
    lower = env.body_pose(top)[0][2] - 5 * BLOCK_HALF  # its height above resting on the middle block
    for i in range(8):
        *_, info = env.step(np.array([0, 0, -lower / xarm_env.MAX_DPOS if i == 0 else 0, 0, 1.0], np.float32))
        assert not info["is_success"]
    assert env.tower_stage() == 2 and env._touching_fingers(top)
    fired, final = settle(env)
    assert fired and final


# ---------------- drawer ----------------
@pytest.mark.parametrize("opening, expected", [(0.09, False), (0.11, True)])
def test_drawer_opened_9cm_fails_11cm_succeeds(opening, expected):
    env = _scene("drawer")
    env.data.qpos[env.model.jnt_qposadr[env.model.joint("drawer").id]] = opening
    fired, final = settle(env)
    assert fired == final == expected


def test_drawer_layouts_turn_and_the_expert_follows():
    """The cabinet turns +-30 deg (v4): over 40 validation seeds its yaw spans most of that,
    and the expert pulls the drawer out along the turned axis on every one tried."""
    env = xarm_env.make_env("drawer", masks=False)
    yaws = []
    for s in range(40):
        env.reset(seed=xarm_env.EVAL_SEED_OFFSET + s)
        yaws.append(env.layout_vector()[2] / scene.CABINET_LEVER)
    assert max(yaws) > math.radians(20) and min(yaws) < -math.radians(20)
    turned = int(np.argmax(np.abs(yaws)))
    ok, _, _ = experts.run_expert(env, xarm_env.EVAL_SEED_OFFSET + turned)
    assert ok


def test_episode_ends_reads_the_peg_and_the_tower():
    """experiments/episode_ends.py's reading of an end state, on states placed as above."""
    from experiments import episode_ends
    env, hole = _insert_scene()
    _place(env, "peg", (*hole, 2 * WALL_HALF + 0.015 + 0.002), roll=math.pi / 2)
    settle(env)
    end = episode_ends.episode_end(env)
    assert end["tilt_deg"] > 80 and end["xy_mm"] < 8 and not end["held"]
    env = _tower_scene()
    _stack(env, TOWER[:2])
    settle(env)
    assert episode_ends.episode_end(env) == {"stage": 1, "held": []}
