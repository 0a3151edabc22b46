"""xarm_env: kinematics, gymnasium API, experts, determinism, masks, perturbations, data."""
import json
import math
import os

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import egocentric
import experts
import files
import scene
import xarm_env
from conftest import run_script


@pytest.mark.parametrize("task", xarm_env.TASKS)
def test_env_checker(task):
    env = xarm_env.make_env(task)
    check_env(env, skip_render_check=False)
    env.close()


def test_registered_with_gymnasium():
    import gymnasium as gym
    env = gym.make("XArm7-tower-v0", render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (64, 64, 3)
    env.close()


def _modified_dh_fk(q):
    """UFACTORY's published modified-DH table for the xArm7 (a_{i-1}, d_i, alpha_{i-1}):
    an independent parametrisation of the same robot."""
    table = [(0, .267, 0), (0, 0, -90), (0, .293, 90), (.0525, 0, 90), (.0775, .3425, 90), (0, 0, 90), (.076, .097, -90)]
    T = np.eye(4)
    for (a, d, al), th in zip(table, q):
        ca, sa, ct, st = math.cos(math.radians(al)), math.sin(math.radians(al)), math.cos(th), math.sin(th)
        T = T @ np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d], [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])
    return T[:3, 3] + T[:3, :3] @ np.array([0, 0, scene.TCP_OFFSET])


def test_forward_kinematics_matches_real_xarm7_and_mujoco():
    env = xarm_env.make_env("pick_place")
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(scene.JOINT_RANGES[:, 0], scene.JOINT_RANGES[:, 1]).clip(-3, 3)
        p, R = scene.forward_kinematics(q)
        assert np.abs(p - _modified_dh_fk(q)).max() < 1e-3  # millimetre agreement with the real robot
        env.data.qpos[env._arm_qadr] = q
        mujoco.mj_forward(env.model, env.data)
        assert np.allclose(p, env.data.site_xpos[env._tcp], atol=1e-9)
        assert np.allclose(R, env.data.site_xmat[env._tcp].reshape(3, 3), atol=1e-9)
    p, R = scene.forward_kinematics(scene.HOME_Q)
    assert abs(p[0] - 0.40) < 0.005 and abs(p[2] - 0.23) < 0.005 and R[2, 2] < -0.99  # pointing down
    with pytest.raises(ValueError, match="7 joint angles"):
        scene.forward_kinematics(np.zeros(6))


def test_ik_tracks_targets_within_joint_limits():
    env = xarm_env.make_env("tower")
    env.reset(seed=0)
    for _ in range(8):  # to (0.56, 0.08, 0.07): well inside the reachable workspace
        env.step(np.array([1.0, 0.5, -1.0, 0.5, 1.0]))
    for _ in range(5):  # the servos trail a moving target by about one step; let them settle
        env.step(np.array([0, 0, 0, 0, 1.0]))
    q = env.state()[5:12]
    assert np.all(q >= scene.JOINT_RANGES[:, 0] - 1e-6) and np.all(q <= scene.JOINT_RANGES[:, 1] + 1e-6)
    assert np.linalg.norm(env.state()[:3] - env.target_pos) < 0.005


@pytest.mark.parametrize("task", xarm_env.TASKS)
def test_expert_succeeds_on_held_out_seeds(task):
    env = xarm_env.make_env(task)
    wins = [experts.run_expert(env, xarm_env.EVAL_SEED_OFFSET + 500 + i)[0] for i in range(3)]
    assert all(wins), wins


@pytest.mark.parametrize("task", xarm_env.FUMBLE_TASKS)
def test_fumbled_demo_recovers_and_labels_stay_the_experts(task):
    """A fumbled demo closes the gripper away from the first grasp goal (executed),
    while every recorded label keeps the gripper open there; the expert then opens,
    grasps again and succeeds. Noise moves the executed action, never the label."""
    env = xarm_env.make_env(task)
    for seed in range(40):  # the first seeds whose fumbled demo succeeds
        env.reset(seed=seed)
        expert = experts.Expert(env, noise=0.1, rng=np.random.default_rng(seed), fumble=True)
        assert len(expert.fumble) == 2
        labels, executed = [], []
        for _ in range(env.max_steps):
            a = expert.act()
            x = expert.executed(a)
            labels.append(a), executed.append(x)
            *_, info = env.step(x)
            if info["is_success"]:
                break
        if info["is_success"]:
            break
    assert info["is_success"], "no fumbled demo succeeded in 40 seeds"
    labels, executed = np.array(labels), np.array(executed)
    first_close = int(np.argmax(executed[:, 4] > 0))
    assert labels[first_close, 4] < 0  # the fumble closed where the expert would not
    assert np.all(executed[first_close:first_close + 4, 4] > 0)  # held closed 4 steps,
    assert np.array_equal(executed[first_close + 4:, 4], labels[first_close + 4:, 4])  # then the labels'
    assert np.any(labels[first_close:, 4] > 0)  # grasped again
    assert np.abs(labels[:, :4] - executed[:, :4]).max() > 0.05  # noise on the executed motion only


def test_success_cannot_be_fooled_by_lifting():
    env = xarm_env.make_env("pick_place")
    env.reset(seed=3)
    expert = experts.Expert(env)
    # Run the expert only up to and including the lift (the pick's 3 phases).
    for _ in range(80):
        if expert.stage >= 3:
            break
        env.step(expert.act())
    assert expert.stage >= 3
    p, _ = env.body_pose(f"block_{env.target_color}")
    assert p[2] > 0.06 and not env.is_success()
    # Holding it over the plate at placing height does not count either.
    plate = env.model.body_pos[env.model.body("plate").id][:2]
    for _ in range(30):
        d = np.r_[plate, scene.PLATE_TOP + scene.BLOCK_HALF + 0.004] - env.target_pos
        env.step(np.r_[np.clip(d / xarm_env.MAX_DPOS, -1, 1), 0, 1])
    assert not env.is_success()


def test_determinism():
    a, b = xarm_env.make_env("insert"), xarm_env.make_env("insert")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(5):
        act = rng.uniform(-1, 1, 5).astype(np.float32)
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
    assert all(np.array_equal(oa[k], ob[k]) for k in ("base", "wrist", "state")) and oa["instruction"] == ob["instruction"]
    oc, _ = a.reset(seed=12)
    assert not np.array_equal(oc["state"], ob["state"]) or not np.array_equal(oc["base"], ob["base"])


def test_masks_cover_the_manipulator_and_nothing_else():
    env = xarm_env.make_env("drawer")
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, info = env.step(np.array([0.5, 0, -1.0, 0, 0], np.float32))
    for cam in xarm_env.CAMERAS:
        mask = info["masks"][cam]
        assert mask.dtype == bool and mask.shape == (64, 64) and mask.any()
        # Hide the robot: the pixels that change are the manipulator's.
        saved = env.model.geom_rgba[env.robot_geoms].copy()
        env.model.geom_rgba[env.robot_geoms, 3] = 0.0
        hidden, _ = env._render_camera(cam)
        env.model.geom_rgba[env.robot_geoms] = saved
        shown, mask2 = env._render_camera(cam)
        changed = np.abs(shown.astype(int) - hidden.astype(int)).sum(-1) > 0
        assert np.array_equal(mask, mask2)
        assert not (changed & ~mask).any(), "mask misses manipulator pixels"
        assert (changed & mask).sum() >= 0.9 * mask.sum(), "mask covers pixels that are not the manipulator"


@pytest.mark.parametrize("name", xarm_env.PERTURBATIONS)
def test_each_perturbation_changes_what_it_names_and_nothing_else(name):
    clean = xarm_env.make_env("pick_place")
    pert = xarm_env.make_env("pick_place", perturbation=name, severity=1.0)
    oc, _ = clean.reset(seed=5)
    op, _ = pert.reset(seed=5)
    objects = lambda env: np.concatenate([env.body_pose(f"block_{c}")[0] for c in scene.COLORS]
                                         + [env.model.body_pos[env.model.body("plate").id]])
    same = {
        "state": np.array_equal(oc["state"], op["state"]),
        "objects": np.allclose(objects(clean), objects(pert)),
        "base": np.array_equal(oc["base"], op["base"]),
        "wrist": np.array_equal(oc["wrist"], op["wrist"]),
        "instruction": oc["instruction"] == op["instruction"],
    }
    changes = {"camera": {"base"}, "robot": {"state", "base", "wrist"}, "language": {"instruction"},
               "light": {"base", "wrist"}, "background": {"base", "wrist"}, "noise": {"base", "wrist"},
               "layout": {"objects", "base", "wrist"}}[name]
    for k, v in same.items():
        assert v == (k not in changes), f"{name}: {k} {'unchanged' if v else 'changed'}"
    if name == "language":
        assert op["instruction"] not in {t.format(color=clean.target_color) for t in xarm_env.TEMPLATES["pick_place"]}
    assert clean.target_color == pert.target_color


@pytest.mark.parametrize("name", xarm_env.PERTURBATIONS)
def test_perturbations_grow_with_severity_and_are_undone_at_the_next_reset(name):
    """What a perturbation names moves less at severity 0.5 than at 1 (and does move);
    the same env reset unperturbed afterwards is bit-equal to a clean one."""
    clean = xarm_env.make_env("pick_place")
    oc, _ = clean.reset(seed=5)
    objects = lambda env: np.concatenate([env.body_pose(f"block_{c}")[0] for c in scene.COLORS])
    model_arrays = lambda env: np.concatenate([np.ravel(getattr(env.model, k)) for k in env.scene_defaults])

    def change(env, obs):
        if name == "robot":
            return np.abs(obs["state"] - oc["state"]).max()
        if name == "layout":
            return np.abs(objects(env) - objects(clean)).max()
        if name == "noise":
            return np.abs(obs["base"].astype(float) - oc["base"]).mean()
        return np.abs(model_arrays(env) - model_arrays(clean)).max()  # camera, light, background: the model's arrays

    sizes = {}
    for sev in (0.5, 1.0):
        env = xarm_env.make_env("pick_place", perturbation=name, severity=sev)
        obs, _ = env.reset(seed=5)
        if name == "language":
            assert obs["instruction"] not in {t.format(color=clean.target_color)
                                              for t in xarm_env.TEMPLATES["pick_place"]}
        else:
            sizes[sev] = change(env, obs)
    if name != "language":
        assert 0 < sizes[0.5] < sizes[1.0], sizes
    env.perturbation = xarm_env.Perturbation()  # the same env, unperturbed from its next reset
    obs, _ = env.reset(seed=5)
    for k in ("state", "base", "wrist"):
        assert np.array_equal(obs[k], oc[k]), k
    assert obs["instruction"] == oc["instruction"] and np.array_equal(model_arrays(env), model_arrays(clean))
    env.close(), clean.close()


def test_bad_actions_and_options():
    env = xarm_env.make_env("pick_place")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="inf"):
        env.step(np.array([0, 0, np.inf, 0, 0]))
    before = env.target_pos.copy()
    env.step(np.array([100.0, 0, 0, 0, 0]))  # clipped to one full step
    assert np.isclose(env.target_pos[0] - before[0], xarm_env.MAX_DPOS)
    with pytest.raises(ValueError, match="unknown task"):
        xarm_env.make_env("juggle")
    with pytest.raises(ValueError, match="unknown perturbation"):
        xarm_env.make_env("tower", perturbation="earthquake")


def test_demo_files_and_corruption(tiny_data, tmp_path):
    info = json.load(open(tiny_data / "robot" / "info.json"))
    assert info["episodes"] == 2 * len(xarm_env.TASKS)
    eps = files.load_dataset(str(tiny_data / "robot"))
    keys = {"observation.images.base", "observation.images.wrist", "observation.state", "action",
            "episode_index", "frame_index", "timestamp", "task"}
    assert keys <= set(eps[0]) and bool(eps[0]["success"])
    T = len(eps[0]["action"])
    assert eps[0]["observation.images.base"].shape == (T, 64, 64, 3) and eps[0]["observation.state"].shape == (T, xarm_env.STATE_DIM)
    assert "mean" in info["stats"]["action"]
    bad = tmp_path / "episode_000000.npz"
    bad.write_bytes(open(tiny_data / "robot" / "episode_000000.npz", "rb").read()[:500])
    with pytest.raises(ValueError, match="episode_000000.npz"):
        files.load_dataset(str(tmp_path))


def test_demo_seeds_stay_below_the_validation_range(tiny_data, tmp_path):
    seeds = files.read_json(str(tiny_data / "robot" / "info.json"))["seeds"]
    assert all(0 <= s < xarm_env.EVAL_SEED_OFFSET for task in seeds.values() for s in task) and len(seeds) == 4
    for bad in (xarm_env.EVAL_SEED_OFFSET, xarm_env.TEST_SEED_OFFSET, -1):
        with pytest.raises(ValueError, match="below the validation range"):
            experts.collect_demos(str(tmp_path / "d"), 1, tasks=("drawer",), seed=bad, progress=False)
    assert not (tmp_path / "d").exists()  # refused before anything was written


def test_parallel_collection_equals_sequential_and_resumes(tiny_data, tmp_path):
    """The tiny_data demos and ego clips came from two workers; one worker gives the
    same files, and a deleted episode is collected again with the same seed."""
    one = tmp_path / "one"
    experts.collect_demos(str(one), episodes_per_task=2, progress=False, workers=1)
    ref = json.load(open(tiny_data / "robot" / "info.json"))
    info = json.load(open(one / "info.json"))
    assert info["seeds"] == ref["seeds"] and info["stats"] == ref["stats"]
    a = files.load_episode(str(one / "episode_000003.npz"))
    b = files.load_episode(str(tiny_data / "robot" / "episode_000003.npz"))
    assert np.array_equal(a["action"], b["action"]) and np.array_equal(a["observation.images.base"],
                                                                       b["observation.images.base"])
    os.remove(one / "episode_000003.npz")
    experts.collect_demos(str(one), episodes_per_task=2, progress=False, workers=2)
    assert json.load(open(one / "info.json"))["seeds"] == ref["seeds"]
    egocentric.collect_ego(str(tmp_path / "ego"), episodes=2, progress=False, workers=1)
    for i in range(2):
        a, b = (files.load_episode(str(d / f"episode_{i:06d}.npz")) for d in (tmp_path / "ego", tiny_data / "ego"))
        assert np.array_equal(a["observation.images.ego"], b["observation.images.ego"])


def test_ego_videos_have_hand_masks_and_no_actions(tiny_data):
    eps = files.load_dataset(str(tiny_data / "ego"))
    assert "action" not in eps[0]
    f, m = eps[0]["observation.images.ego"], eps[0]["observation.masks.ego"]
    assert f.shape[1:] == (64, 64, 3) and m.shape == f.shape[:3] and m.any()
    assert json.load(open(tiny_data / "ego" / "info.json"))["fps"] != xarm_env.CONTROL_HZ


def test_real_video_folder(tmp_path):
    import cv2
    w = cv2.VideoWriter(str(tmp_path / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, (96, 96))
    for i in range(10):
        frame = np.zeros((96, 96, 3), np.uint8)
        frame[:, i * 5:i * 5 + 20] = 200
        w.write(frame)
    w.release()
    vids = egocentric.load_video_folder(str(tmp_path))
    assert len(vids) == 1 and vids[0][0].shape == (10, 64, 64, 3) and vids[0][1] is None
    (tmp_path / "broken.mp4").write_bytes(b"not a video")
    with pytest.raises(ValueError, match="broken.mp4"):
        egocentric.load_video_folder(str(tmp_path))
    with pytest.raises(FileNotFoundError):
        egocentric.load_video_folder(str(tmp_path / "empty"))


def test_check_command_json():
    p = run_script("experts.py", "--check", "--episodes", "1", "--tasks", "drawer", "--json")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["success"] == {"drawer": 1.0} and out["step_ms"] > 0


def test_state_carries_the_commanded_pose():
    env = xarm_env.make_env("pick_place")
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (xarm_env.STATE_DIM,)
    obs, *_ = env.step(np.array([0.5, -0.5, 0.2, 0.3, 1.0], np.float32))
    assert np.allclose(obs["state"][12:15], env.target_pos, atol=1e-6)
    assert np.isclose(obs["state"][15], env.target_yaw, atol=1e-6) and obs["state"][16] == 1.0


@pytest.mark.parametrize("task", xarm_env.TASKS)
def test_expert_pauses_only_while_the_gripper_moves(task):
    """Designed for imitation: a step without translation belongs to a grip phase,
    and each grip phase ends within 3 steps, on the gripper opening."""
    env = xarm_env.make_env(task)
    env.reset(seed=xarm_env.EVAL_SEED_OFFSET + 7)
    expert = experts.Expert(env)
    still = 0
    for _ in range(env.max_steps):
        a = expert.act()
        if np.linalg.norm(a[:4]) < 1e-9:
            assert expert.stage < len(expert.plan) and expert.plan[expert.stage][0] == "grip"
            still += 1
        *_, info = env.step(a)
        if info["is_success"]:
            break
    assert info["is_success"]
    n_grip = sum(p[0] == "grip" for p in expert.plan)
    assert 0 < still <= 3 * n_grip, (still, n_grip)


def test_layout_vector_follows_each_object():
    """Moving one block 1 cm moves its own two entries of the layout vector by 1 cm, nothing else;
    turning it by a quarter turn changes nothing (a cube's symmetry)."""
    env = xarm_env.make_env("tower", masks=False)
    env.reset(seed=0)
    v0 = env.layout_vector()
    adr = env.model.jnt_qposadr[env.model.body_jntadr[env.model.body("block_green").id]]
    env.data.qpos[adr] += 0.01
    mujoco.mj_forward(env.model, env.data)
    dv = env.layout_vector() - v0
    assert np.allclose(dv, np.eye(9)[3] * 0.01, atol=1e-9)
    q = env.data.qpos[adr + 3:adr + 7].copy()
    mujoco.mju_mulQuat(env.data.qpos[adr + 3:adr + 7], scene.yaw_quat(math.pi / 2), q)
    mujoco.mj_forward(env.model, env.data)
    assert np.allclose(env.layout_vector() - v0, np.eye(9)[3] * 0.01, atol=1e-6)


def test_layouts_command_json():
    p = run_script("xarm_env.py", "--layouts", "--episodes", "5", "--train", "20", "--json")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert {t: r["dims"] for t, r in out.items()} == {"pick_place": 8, "tower": 9, "drawer": 3, "insert": 5}
    for r in out.values():  # 20 demo layouts leave held-out ones centimetres away, never on top of one
        assert 0.005 < r["held_out_to_train"] < 0.3


def test_expert_future_is_the_experts_continuation_and_leaves_the_env_as_it_was():
    """Table 3's oracle: expert_future is the frames the expert it is given then makes
    (base camera, every stride-th step), and the look-ahead changes nothing: an episode
    with it is bit-equal to its twin without."""
    env, twin = xarm_env.make_env("insert", masks=False), xarm_env.make_env("insert", masks=False)
    env.reset(seed=xarm_env.EVAL_SEED_OFFSET + 3)
    twin.reset(seed=xarm_env.EVAL_SEED_OFFSET + 3)
    expert, twin_expert = experts.Expert(env), experts.Expert(twin)
    for t in range(24):
        if t % 8 == 0:
            future = experts.expert_future(env, experts.Expert.from_scene(env), 8, 2)
            snap, ahead = env.snapshot(), experts.Expert.from_scene(env)
            frames = [env.camera_image("base")]
            for k in range(1, 9):
                env.advance(ahead.act())
                frames += [env.camera_image("base")] if k % 2 == 0 else []
            env.restore(snap)
            assert future.shape == (5, 64, 64, 3) and np.array_equal(future, np.stack(frames))
        obs, *_ = env.step(expert.act())
        obs_twin, *_ = twin.step(twin_expert.act())
        assert np.array_equal(obs["base"], obs_twin["base"]) and np.array_equal(obs["state"], obs_twin["state"])
    env.close()
    twin.close()


def _drive(env, seed, steps, noise=0.2, random_steps=0):
    """A perturbed policy: the expert with DART noise and, where the task has one, a
    fumbled first grasp, its first `random_steps` actions uniform at random."""
    rng = np.random.default_rng(seed)
    driver = experts.Expert(env, noise=noise, rng=rng, fumble=env.task in xarm_env.FUMBLE_TASKS)
    for t in range(steps):
        a = driver.executed(driver.act())
        _, _, _, _, info = env.step(rng.uniform(-1, 1, 5).astype(np.float32) if t < random_steps else a)
        if info["is_success"]:
            return True
    return False


def test_an_expert_from_the_scene_takes_over_a_perturbed_episode():
    """The oracle's expert is rebuilt from the live scene at every look-ahead. Rebuilt so
    every 2 steps, as the oracle does, it finishes >= 90% of the episodes that a perturbed
    policy hands it (missed grasps, objects held, carried or placed; the shadow expert
    that only moved forward finished 0 of 69), and the hand-offs include held objects."""
    drive = {"pick_place": (15, 25, 35, 45), "tower": (20, 40, 60, 80), "drawer": (10, 15, 20, 30),
             "insert": (15, 30, 45, 60)}
    outcomes, stages = [], []
    for task, lengths in drive.items():
        for i in range(8):
            env = xarm_env.make_env(task, masks=False)
            seed = xarm_env.EVAL_SEED_OFFSET + 100 + i
            env.reset(seed=seed)
            if not _drive(env, seed, steps=lengths[i % 4], random_steps=(0, 6)[i % 2]):
                stages.append(experts.Expert.from_scene(env).stage)
                ok = False
                for t in range(env.max_steps):
                    if t % 2 == 0:
                        taker = experts.Expert.from_scene(env)
                    if env.step(taker.act())[4]["is_success"]:
                        ok = True
                        break
                outcomes.append(ok)
            env.close()
    assert len(outcomes) >= 24 and np.mean(outcomes) >= 0.9, outcomes
    assert sum(s > 0 for s in stages) >= 5, stages


def test_the_scene_names_the_experts_phase():
    """Expert.scene_stage from privileged checks alone agrees with the expert that drove
    the scene: approach before the grasp, the grasp's close where the fingers close at the
    handle, rise while a held object is low, carry once lifted; the tower's second
    transfer once its first placement stands released."""
    want = {"pick_place": {0: 0, 2: 2, 3: 3}, "insert": {0: 0, 2: 2, 3: 3}, "drawer": {0: 0, 1: 1, 2: 2},
            "tower": {0: 0, 2: 2, 3: 3, 5: 5, 6: 6, 8: 8, 9: 9}}
    for task, expected in want.items():
        env = xarm_env.make_env(task, masks=False)
        env.reset(seed=xarm_env.EVAL_SEED_OFFSET)
        expert, seen = experts.Expert(env), {}
        for _ in range(env.max_steps):  # the scene's reading at the first step of each of the expert's phases
            seen.setdefault(expert.stage, experts.Expert.from_scene(env).stage)
            if env.step(expert.act())[4]["is_success"]:
                break
        assert {k: seen.get(k) for k in expected} == expected, (task, seen)
        env.close()
