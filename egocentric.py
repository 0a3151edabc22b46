"""The egocentric stand-in for human video (Method, "Action-free Egocentric
Pre-training"): a floating human-like hand that picks, pushes and places objects,
filmed by a head camera that sways and turns, at 30 fps, stored without actions but
with hand masks; and a reader for folders of real videos. The latent action
tokenizer pre-trains on these beside the robot demos (train.py --stage tokenizer).

    python egocentric.py --episodes 80        # the clips train.py would generate
"""
import argparse
import glob
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, as xarm_env.py (mujoco reads it on import)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import files  # noqa: E402
import scene
import xarm_env  # noqa: E402

EGO_FPS = 30
SKIN = (0.86, 0.66, 0.52)


def build_ego_xml(rng):
    """A table with 3-4 random objects and a kinematic hand (palm + 5 fingers)."""
    objs = []
    for i in range(4):
        shape = rng.choice(["box", "cylinder", "sphere"])
        r = rng.uniform(0.017, 0.028)
        size = {"box": f"{r} {r} {r}", "cylinder": f"{r} {r}", "sphere": f"{r}"}[shape]
        rgb = rng.uniform(0.05, 1.0, 3)
        objs.append(f'<body name="obj{i}" pos="{0.3 + 0.1 * i} 0 {r}"><freejoint/>'
                    f'<geom type="{shape}" size="{size}" mass="0.05" rgba="{scene.fmt_vec(rgb)} 1" '
                    f'friction="1 0.01 0.001"/></body>')
    fingers = []
    for j, y in enumerate((-0.03, -0.01, 0.01, 0.03)):
        fingers.append(f'<body name="f{j}" pos="0.045 {y} 0"><joint name="f{j}" axis="0 1 0" range="0 1.4" '
                       f'damping="0.5"/><geom class="skin" type="capsule" fromto="0 0 0 0.045 0 0" size="0.008"/>'
                       f'</body>')
    fingers.append('<body name="thumb" pos="0.0 -0.045 0" euler="0 0 -0.7"><joint name="thumb" axis="1 0 0" '
                   'range="-1.2 0" damping="0.5"/><geom class="skin" type="capsule" fromto="0 0 0 0.03 -0.02 0" '
                   'size="0.009"/></body>')
    table_rgb1, table_rgb2 = rng.uniform(0.2, 0.95, 3), rng.uniform(0.2, 0.95, 3)
    return f"""
<mujoco model="ego">
  <option timestep="{scene.PHYSICS_DT}" gravity="0 0 -9.81"/>
  <visual><quality shadowsize="0" offsamples="0"/><global offwidth="256" offheight="256"/>
    <headlight ambient="{rng.uniform(0.25, 0.45):.3f} 0.35 0.35" diffuse="0.4 0.4 0.4"/></visual>
  <asset>
    <texture name="t" type="2d" builtin="{rng.choice(['checker', 'gradient'])}" rgb1="{scene.fmt_vec(table_rgb1)}"
             rgb2="{scene.fmt_vec(table_rgb2)}" width="64" height="64"/>
    <material name="table" texture="t" texrepeat="{rng.integers(2, 9)} {rng.integers(2, 9)}"/>
  </asset>
  <default><default class="skin"><geom rgba="{scene.fmt_vec(np.array(SKIN) * rng.uniform(0.8, 1.1))} 1"
      contype="0" conaffinity="0"/></default></default>
  <worldbody>
    <light pos="{rng.uniform(0, 0.8):.2f} {rng.uniform(-0.5, 0.5):.2f} 1.5" dir="0 0 -1" diffuse="0.6 0.6 0.6"/>
    <geom name="table" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" material="table"/>
    <geom type="box" size="0.02 1.5 1" pos="{rng.uniform(1.1, 1.4):.2f} 0 0.5"
          rgba="{scene.fmt_vec(rng.uniform(0.1, 0.9, 3))} 1" contype="0" conaffinity="0"/>
    <geom type="box" size="0.02 1.5 1" pos="-0.4 0 0.5" rgba="{scene.fmt_vec(rng.uniform(0.1, 0.9, 3))} 1"
          contype="0" conaffinity="0"/>
    <body name="head" mocap="true" pos="0 0 0.6"><camera name="ego" fovy="65"/></body>
    <body name="hand" mocap="true" pos="0.3 0 0.2">
      <geom name="palm" class="skin" type="box" size="0.045 0.042 0.012" contype="1" conaffinity="1"/>
      <geom class="skin" type="capsule" fromto="-0.06 0 0.005 -0.14 0 0.02" size="0.025"/>
      {"".join(fingers)}
    </body>
    {"".join(objs)}
  </worldbody>
  <actuator>
    {"".join(f'<position joint="f{j}" kp="2" kv="0.1"/>' for j in range(4))}
    <position joint="thumb" kp="2" kv="0.1"/>
  </actuator>
</mujoco>"""


def _min_jerk(a, b, n):
    s = np.linspace(0, 1, max(n, 2))[:, None]
    s = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    return a + (b - a) * s


def generate_ego_video(seed, image_size=xarm_env.IMAGE_SIZE):
    """One action-free egocentric clip: frames (T,H,W,3) uint8 and hand masks (T,H,W)."""
    rng = np.random.default_rng(seed)
    m = mujoco.MjModel.from_xml_string(build_ego_xml(rng))
    d = mujoco.MjData(m)
    objs = [m.body(f"obj{i}").id for i in range(4)]
    adr = [m.jnt_qposadr[m.body_jntadr[b]] for b in objs]
    pts = []
    while len(pts) < 5:  # 4 objects + a place target
        p = rng.uniform([0.3, -0.22], [0.6, 0.22])
        if all(np.linalg.norm(p - q) > 0.08 for q in pts):
            pts.append(p)
    for a, p in zip(adr, pts[:4]):
        d.qpos[a:a + 2] = p
    mujoco.mj_forward(m, d)
    hand_geoms = {g for g in range(m.ngeom) if xarm_env.is_descendant(m, m.geom_bodyid[g], m.body("hand").id)}
    speed = rng.uniform(0.12, 0.22)  # m/s: a human hand filmed at 30 fps moves far less per frame
    family = rng.choice(["pick_place", "stack", "push"])
    src, dst = rng.choice(4, 2, replace=False)
    grasp_z = d.xpos[objs[src]][2] + 0.045
    home = np.array([0.25 + rng.uniform(-0.05, 0.05), rng.uniform(-0.15, 0.15), 0.22])
    obj_p = d.xpos[objs[src]].copy()
    if family == "pick_place":
        goal = np.r_[pts[4], grasp_z]
    elif family == "stack":
        goal = d.xpos[objs[dst]] + [0, 0, 0.045 + 2 * (d.xpos[objs[src]][2])]
    # waypoints (position, grip 0..1, attached?)
    if family == "push":
        direction = pts[4] - obj_p[:2]
        direction /= np.linalg.norm(direction)
        behind = np.r_[obj_p[:2] - direction * 0.07, 0.03]
        wps = [(home, 0, False), (behind + [0, 0, 0.1], 0, False), (behind, 0.3, False),
               (np.r_[behind[:2] + direction * 0.15, 0.03], 0.3, False), (home, 0, False)]
    else:
        wps = [(home, 0, False), (np.r_[obj_p[:2], 0.16], 0, False), (np.r_[obj_p[:2], grasp_z], 0, False),
               (np.r_[obj_p[:2], grasp_z], 1, True), (np.r_[obj_p[:2], 0.17], 1, True),
               (np.r_[goal[:2], 0.17], 1, True), (goal, 1, True), (goal, 0, False), (home, 0, False)]
    frames, masks = [], []
    renderer = mujoco.Renderer(m, image_size, image_size)
    head0 = np.array([-0.1 + rng.uniform(-0.05, 0.05), rng.uniform(-0.25, 0.25), 0.62 + rng.uniform(-0.05, 0.05)])
    look0 = np.array([0.45, 0, 0.0])
    phase = rng.uniform(0, 2 * np.pi, 3)
    hand_yaw = rng.uniform(-0.6, 0.6)
    offset, attached = None, False
    substeps = int(round(1.0 / (EGO_FPS * scene.PHYSICS_DT)))
    t = 0
    pos = wps[0][0]
    for (p_next, grip, attach) in wps[1:]:
        n = int(np.linalg.norm(p_next - pos) / speed * EGO_FPS) + 4
        for p in _min_jerk(pos, p_next, n):
            d.mocap_pos[m.body("hand").mocapid[0]] = p
            d.mocap_quat[m.body("hand").mocapid[0]] = scene.yaw_quat(hand_yaw)
            d.ctrl[:4] = 1.2 * grip
            d.ctrl[4] = -1.0 * grip
            # Head motion: slow sway and a gaze that follows the hand a little.
            head = head0 + 0.03 * np.sin(t / EGO_FPS * np.array([0.9, 1.3, 0.7]) + phase)
            look = 0.6 * look0 + 0.4 * np.r_[p[:2], 0]
            right, up, f = scene.xyaxes(head, look)
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, np.stack([right, up, -f], 1).ravel())
            d.mocap_pos[m.body("head").mocapid[0]], d.mocap_quat[m.body("head").mocapid[0]] = head, q
            if attach and not attached:
                offset, attached = d.xpos[objs[src]] - p, True
            if not attach:
                attached = False
            if attached:  # a kinematic grasp: the object follows the palm
                d.qpos[adr[src]:adr[src] + 3] = p + offset
                d.qvel[m.body_dofadr[objs[src]]:m.body_dofadr[objs[src]] + 6] = 0
            mujoco.mj_step(m, d, nstep=substeps)
            renderer.update_scene(d, camera="ego")
            frames.append(renderer.render().copy())
            renderer.enable_segmentation_rendering()
            seg = renderer.render()
            renderer.disable_segmentation_rendering()
            masks.append((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], list(hand_geoms)))
            t += 1
        pos = p_next
    renderer.close()
    return np.stack(frames), np.stack(masks), str(family)


def _write_ego(job):
    i, seed, image_size, out_dir = job
    path = os.path.join(out_dir, f"episode_{i:06d}.npz")
    if not os.path.exists(path):
        frames, masks, family = generate_ego_video(seed + i, image_size)
        T = len(frames)
        files.save_npz(path, **{"observation.images.ego": frames, "observation.masks.ego": masks,
                               "episode_index": np.full(T, i, np.int64), "frame_index": np.arange(T),
                               "timestamp": (np.arange(T) / EGO_FPS).astype(np.float32),
                               "family": np.array(family)})


def collect_ego(out_dir="data/ego", episodes=80, seed=100000, image_size=xarm_env.IMAGE_SIZE, progress=True,
                workers=None):
    """Write action-free egocentric clips (frames, hand masks; no actions), one clip
    per job across worker processes. Resumes: clips already on disk are kept."""
    import multiprocessing as mp
    from tqdm import tqdm
    os.makedirs(out_dir, exist_ok=True)
    jobs = [(i, seed, image_size, out_dir) for i in range(episodes)]
    workers = max(1, min(episodes, workers or os.cpu_count() or 1))
    with mp.get_context("spawn").Pool(workers) as pool:
        for _ in tqdm(pool.imap_unordered(_write_ego, jobs), total=episodes, desc="ego videos",
                      disable=not progress):
            pass
    files.write_json(os.path.join(out_dir, "info.json"), {
        "fps": EGO_FPS, "episodes": episodes, "image_size": image_size, "actions": None,
        "features": {"observation.images.ego": "uint8 (T,H,W,3)", "observation.masks.ego": "bool (T,H,W) hand"}})
    return episodes


def load_video_folder(folder, image_size=xarm_env.IMAGE_SIZE):
    """Real videos: every *.mp4 in `folder` (masks optional, as NAME.mask.mp4,
    white = hand). Returns a list of (frames uint8 (T,H,W,3) RGB, masks or None)."""
    import cv2
    paths = sorted(p for p in glob.glob(os.path.join(folder, "*.mp4")) if not p.endswith(".mask.mp4"))
    if not paths:
        raise FileNotFoundError(f"no .mp4 videos in {folder}")

    def read(path, gray=False):
        cap = cv2.VideoCapture(path)
        out = []
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frame = cv2.resize(frame, (image_size, image_size), interpolation=cv2.INTER_AREA)
            out.append(frame[..., 0] > 127 if gray else frame[..., ::-1])
        cap.release()
        if len(out) < 2:
            raise ValueError(f"could not decode video {path} (fewer than 2 frames read)")
        return np.stack(out)

    videos = []
    for p in paths:
        frames = read(p)
        mp = p[:-4] + ".mask.mp4"
        masks = read(mp, gray=True)[:len(frames)] if os.path.exists(mp) else None
        videos.append((frames, masks))
    return videos


def main(argv=None):
    p = argparse.ArgumentParser(description="Generate the egocentric stand-in clips.")
    p.add_argument("--episodes", type=int, default=80, help="clips to generate")
    p.add_argument("--out", default="data/ego", help="output folder")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    t0 = time.time()
    collect_ego(a.out, a.episodes)
    print(f"{a.episodes} ego clips in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    sys.exit(main())
