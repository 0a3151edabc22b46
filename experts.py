"""Scripted experts and the robot demonstrations they record: the stand-in for the
paper's teleoperated robot data (Experiments, "Experimental Setup"), and the oracle
row of its Table 3 (the expert's noise-free future from a policy's live state).

  * `Expert`: privileged-state plans written to be imitated: funnel moves from the
    live simulator state, pauses only on the gripper, optional fumbled first grasps
    to recover from; `from_scene` starts a plan at the phase a policy-driven scene is in;
  * `run_expert` (DART labels: the expert's action recorded, a noisy one executed),
    `expert_future` (the look-ahead, the simulator put back afterwards);
  * demos on disk with LeRobot's key names, one file per episode, collected in
    worker processes and resumable (files.load_dataset reads them back).

    python experts.py --check --episodes 40                 # every expert's success on held-out seeds
    python experts.py --collect --episodes-per-task 200     # the demos train.py would collect
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

import files
import scene
import xarm_env

class Expert:
    """Scripted expert, designed to be imitated from what the policy observes.

    A plan is a list of phases. A `move` heads for a goal computed from the live
    simulator state (so the expert corrects for noise and slips) along a funnel:
    the goal height rises with the remaining horizontal (and yaw) error, so the
    gripper travels high, descends while it arrives and never stops between
    phases; far from the goal every action is at full speed. A `grip` holds the
    pose while the gripper closes or opens, and ends on the gripper opening, which
    the state shows. No phase waits on a hidden counter, so the expert's action is
    a function of the scene and the state the policy sees (the fumble's grip, which
    counts steps, is executed but never recorded).
    """
    FUNNEL = 3.0       # m of clearance per m of horizontal error (moves): steep, to pass beside a stack
    YAW_WEIGHT = 0.05  # m of "error" per rad of yaw error, in the funnel

    def __init__(self, env, noise=0.0, rng=None, fumble=False):
        self.env, self.noise = env, noise
        self.rng = rng or np.random.default_rng(0)
        self.stage = 0
        self.memo = {}  # what a phase fixes when it starts (a rise's goal, the pull's end, the peg's turn in hand)
        self.plan = getattr(self, f"_plan_{env.task}")()
        self.fumble, self.fumble_stage = (self._plan_fumble() if fumble and env.task in xarm_env.FUMBLE_TASKS else []), 0
        self.fumble_missed = None  # set when the fumble ends: did the gripper close on nothing?

    # Phases: ("move", goal_fn -> (xyz, yaw), gripper, lift m, funnel slope, tolerance m)
    #         ("grip", gripper, done_fn -> bool)
    def _move(self, goal, grip, lift=0.10, slope=FUNNEL, tol=0.004):
        return ("move", goal, grip, lift, slope, tol)

    def _grip(self, grip, done):
        return ("grip", grip, done)

    def _grasp_yaw(self, obj_yaw, period=math.pi / 2):
        return scene.wrap_angle(obj_yaw - self.env.closing_axis_angle, period)

    def _pick(self, body, width, grip_z):
        """Over the object, down the funnel, close until the fingers hold it, lift."""
        e = self.env
        at = lambda: (np.r_[e.body_pose(body)[0][:2], grip_z], self._grasp_yaw(e.body_pose(body)[1]))
        return [self._move(at, -1), self._grip(1, lambda: self.env.gripper_opening < width + 0.004),
                self._move(self._rise(0.06), 1, lift=0.0, tol=0.01)]  # straight up, clear of its neighbours

    def _place(self, goal, width, lift=0.10, slope=FUNNEL, tol=0.004):
        """Carry to `goal` (the TCP pose at release), open until the fingers clear it."""
        return [self._move(goal, 1, lift, slope, tol), self._grip(-1, lambda: self.env.gripper_opening > width + 0.012),
                self._move(self._rise(0.06), -1, lift=0.0)]

    def _rise(self, dz):
        """Goal dz above where the gripper is when the phase starts."""
        key = object()

        def goal():
            return self._once(key, lambda: (self.env.target_pos + [0, 0, dz], self.env.target_yaw))
        return goal

    def _once(self, key, value):
        """value() the first time `key` is asked for, the same answer after."""
        if key not in self.memo:
            self.memo[key] = value()
        return self.memo[key]

    def _plan_pick_place(self):
        e = self.env
        b, w = f"block_{e.target_color}", 2 * scene.BLOCK_HALF
        plate = lambda: (np.r_[e.model.body_pos[e.model.body("plate").id][:2], scene.PLATE_TOP + scene.BLOCK_HALF + 0.004],
                         e.target_yaw)
        return self._pick(b, w, scene.BLOCK_HALF) + self._place(plate, w)

    def _plan_tower(self):
        """Two transfers in the named order: the middle block onto the bottom one, then
        the top block onto the middle one (each released 4 mm above its support)."""
        e = self.env
        w = 2 * scene.BLOCK_HALF

        def on(lower, height):
            return lambda: (np.r_[e.body_pose(f"block_{lower}")[0][:2], height],
                            self._grasp_yaw(e.body_pose(f"block_{lower}")[1]))
        bottom, middle, top = scene.TOWER
        return (self._pick(f"block_{middle}", w, scene.BLOCK_HALF) + self._place(on(bottom, 3 * scene.BLOCK_HALF + 0.004), w)
                + self._pick(f"block_{top}", w, scene.BLOCK_HALF) + self._place(on(middle, 5 * scene.BLOCK_HALF + 0.004), w))

    def _plan_drawer(self):
        e = self.env
        cab_yaw = scene.quat_yaw(e.model.body_quat[e.model.body("cabinet").id])
        yaw = self._grasp_yaw(cab_yaw, math.pi)  # close the fingers along the pull, across the bar
        out_dir = -np.array([math.cos(cab_yaw), math.sin(cab_yaw)])  # the drawer slides out along the cabinet's -x
        handle = lambda: e.data.geom_xpos[e.model.geom("handle").id].copy()

        def out():  # 13 cm out of the cabinet from where the handle was grasped
            return np.r_[self._once("pull", lambda: handle()[:2] + 0.13 * out_dir), handle()[2]], yaw
        # Half-open on the way down: fully open, a finger would land on the cabinet's top.
        return [self._move(lambda: (handle(), yaw), -0.1), self._grip(1, lambda: self.env.gripper_opening < 0.02),
                self._move(out, 1, lift=0.0)]

    def _plan_insert(self):
        e = self.env
        hole = lambda: e.model.body_pos[e.model.body("fixture").id][:2].copy()
        grip_z = 2 * scene.PEG_HALF - 0.01  # the pads' lower ends clear the fixture when released

        def over_hole():
            # The peg turns with the gripper: align its faces to the hole's (yaw 0, period
            # 90 deg), and aim the peg, not the TCP, at the hole (offset measured live).
            peg, peg_yaw = e.body_pose("peg")
            in_hand = self._once("peg_in_hand", lambda: scene.wrap_angle(peg_yaw - e.tcp_yaw, math.pi / 2))
            tcp = e.tcp_pos
            return np.r_[hole() + (tcp[:2] - peg[:2]), grip_z + 0.004], scene.wrap_angle(-in_hand, math.pi / 2)
        # A steep funnel: the peg enters the 38 mm hole only once within 3 mm of its axis.
        return self._pick("peg", 0.03, grip_z) + self._place(over_hole, 0.03, lift=0.10, slope=6.0, tol=0.003)

    def _plan_fumble(self):
        """A wrong first grasp, executed but never recorded as an action (DART-style,
        Laskey et al. 2017): the gripper closes 35-50 mm to one side of the first
        grasp goal, across the fingers' closing axis, or 35-50 mm above it, and stays
        closed 4 steps; only a clean miss is kept. The labels meanwhile are the plan's
        own actions for the states the fumble leads to, so the demos show how to
        recover from a missed grasp (open, rise, approach again), which a policy that
        misses needs and clean demos never show."""
        goal, r = self.plan[0][1], self.rng
        side, size = r.random() < 0.5, r.choice([-1, 1]) * r.uniform(0.035, 0.05)

        def beside():
            pos, yaw = goal()
            if not side:
                return pos + [0, 0, abs(size)], yaw
            across = yaw + self.env.closing_axis_angle + math.pi / 2  # the TCP yaw turns the closing axis
            return pos + size * np.array([math.cos(across), math.sin(across), 0.0]), yaw
        closed = [0]

        def held_closed():  # counts the steps of this grip phase
            closed[0] += 1
            return closed[0] > 4
        return [self._move(beside, -1), self._grip(1, held_closed)]

    def executed(self, a):
        """The action the demo executes for the label `a`: the fumble's while one
        is under way, else `a` plus N(0, noise) on the motion (DART: the noise moves
        the robot off the expert's path; the label stays the expert's)."""
        if self.fumble_stage < len(self.fumble):
            x, self.fumble_stage = self._follow(self.fumble, self.fumble_stage)
            if self.fumble_stage < len(self.fumble):
                return x
            # A fumble that pinched the object is no miss: its demo would label
            # "open" while the object is held, so run_expert does not keep it.
            self.fumble_missed = self.env.gripper_opening < 0.01
        x = a.copy()
        if self.noise > 0:
            x[:4] += self.rng.normal(0, self.noise, 4)
        return np.clip(x, -1, 1).astype(np.float32)

    def act(self):
        """The expert's action for the current state (a demo's label)."""
        a, self.stage = self._follow(self.plan, self.stage)
        return a

    @classmethod
    def from_scene(cls, env):
        """An expert whose plan starts at the phase the live scene is in, read from
        privileged checks alone (what is held, what is placed, how high), with nothing
        carried over from earlier steps: what the expert would do from a state that
        another controller (a policy) drove, for Table 3's oracle look-ahead."""
        expert = cls(env)
        expert.stage = expert.scene_stage()
        return expert

    def scene_stage(self):
        """The plan's phase for the current scene. A transfer is 6 phases (approach, close,
        rise, carry, open, rise): held and placed, or just let go but not yet open -> open;
        placed and let go, fingers still at it -> rise; held -> close while the fingers
        still close, then rise while low, else carry; else approach (which also opens a
        gripper closed on nothing, as after a missed grasp)."""
        e, task = self.env, self.env.task
        if task == "drawer":  # approach, close, pull
            if e.holds("drawer"):
                return 1 if e.gripper_opening > 0.02 else 2
            handle = e.data.geom_xpos[e.model.geom("handle").id]
            return 1 if e.gripper_command > 0 and np.linalg.norm(e.tcp_pos - handle) < 0.015 else 0
        w = 2 * scene.BLOCK_HALF
        if task == "tower":
            _, middle, top = (f"block_{c}" for c in scene.TOWER)  # the bottom block stays put
            n, h = e.tower_stage(), scene.BLOCK_HALF
            if n == 2:
                return self._transfer_stage(6, top, w, True, h)
            if n == 1 and (e.holds(middle) or (not e.holds(top) and self._just_released(middle))):
                return self._transfer_stage(0, middle, w, True, h)
            return self._transfer_stage(6, top, w, False, h) if n == 1 else self._transfer_stage(0, middle, w, False, h)
        if task == "pick_place":
            body = f"block_{e.target_color}"
            p = e.body_pose(body)[0]
            plate = e.model.body_pos[e.model.body("plate").id]
            on_top = abs(p[2] - scene.PLATE_TOP - scene.BLOCK_HALF) < 0.006
            placed = np.linalg.norm(p[:2] - plate[:2]) < 0.05 and on_top
            return self._transfer_stage(0, body, w, placed, scene.BLOCK_HALF)
        p = e.body_pose("peg")[0]
        hole = e.model.body_pos[e.model.body("fixture").id]
        placed = np.linalg.norm(p[:2] - hole[:2]) < 0.008 and p[2] < scene.PEG_HALF + 0.02
        return self._transfer_stage(0, "peg", 0.03, placed, scene.PEG_HALF)

    def _just_released(self, body):
        """The gripper still at `body`: within 3 cm across and 5 cm above its centre."""
        d = self.env.tcp_pos - self.env.body_pose(body)[0]
        return bool(np.linalg.norm(d[:2]) < 0.03 and -0.01 < d[2] < 0.05)

    def _transfer_stage(self, first, body, width, placed, rest_z, lifted=0.03):
        """The phase within the transfer of `body` whose plan starts at phase `first`; the
        thresholds are the plan's own (_pick's and _place's grip checks)."""
        e = self.env
        if placed:
            near = self._just_released(body)
            if e.holds(body) or (near and e.gripper_opening < width + 0.012):
                return first + 4
            return first + 5 if near else first + 6
        if e.holds(body):
            if e.gripper_opening > width + 0.004:
                return first + 1
            # Low and away from where it goes: just grasped, so rise; low over its goal: the carry's descent.
            over_goal = np.linalg.norm(self.plan[first + 3][1]()[0][:2] - e.tcp_pos[:2]) < 0.03
            return first + 3 if e.body_pose(body)[0][2] > rest_z + lifted or over_goal else first + 2
        d = e.tcp_pos - e.body_pose(body)[0]
        closing_on_it = e.gripper_command > 0 and np.linalg.norm(d[:2]) < 0.01 and abs(d[2]) < 0.015
        return first + 1 if closing_on_it else first

    def snapshot(self):
        """Where the plan stands (phase, fumble phase, what started phases fixed), for restore()."""
        return self.stage, self.fumble_stage, dict(self.memo)

    def restore(self, snap):
        self.stage, self.fumble_stage, memo = snap
        self.memo = dict(memo)

    def _follow(self, plan, stage):
        """The action of phase `stage` of `plan`, advancing past finished phases.
        Returns (action, stage)."""
        e = self.env
        a = np.zeros(xarm_env.ACTION_DIM)
        while stage < len(plan):
            phase = plan[stage]
            if phase[0] == "grip":
                _, grip, done = phase
                if done() and abs(e.gripper_command - grip) < 1e-6:
                    stage += 1
                    continue
                a[4] = grip
                break
            _, goal_fn, grip, lift, slope, tol = phase
            pos, yaw = goal_fn()
            dyaw = scene.wrap_angle(yaw - e.target_yaw)
            err_xy = np.linalg.norm(pos[:2] - e.target_pos[:2]) + self.YAW_WEIGHT * abs(dyaw)
            goal = np.clip(np.r_[pos[:2], pos[2] + min(lift, slope * max(0.0, err_xy - tol / 2))],
                           xarm_env.WORKSPACE_LO, xarm_env.WORKSPACE_HI)
            dpos = goal - e.target_pos
            if np.linalg.norm(pos - e.target_pos) < tol and abs(dyaw) < 0.03 and abs(e.gripper_command - grip) < 1e-6:
                stage += 1
                continue
            a = np.r_[np.clip(dpos / xarm_env.MAX_DPOS, -1, 1), np.clip(dyaw / xarm_env.MAX_DYAW, -1, 1), grip]
            break
        else:  # plan finished: hold still, open
            a[4] = -1
        return np.clip(a, -1, 1).astype(np.float32), stage


def expert_future(env, expert, horizon, stride):
    """The scripted expert's noise-free future from the current state: base-camera
    frames o_t, o_{t+stride}, ..., o_{t+horizon} ((horizon/stride + 1, H, W, 3) uint8,
    no perturbation), with the simulator and the expert put back as they were. It is
    what a policy's latent actions would encode if it acted as the expert would from
    here: the oracle row of Table 3."""
    env_snap, expert_snap = env.snapshot(), expert.snapshot()
    frames = [env.camera_image("base")]
    for k in range(1, horizon + 1):
        env.advance(expert.act())
        if k % stride == 0:
            frames.append(env.camera_image("base"))
    env.restore(env_snap)
    expert.restore(expert_snap)
    return np.stack(frames)


def run_expert(env, seed, noise=0.0, record=False, fumble=0.0):
    """One expert episode; with probability `fumble` (drawn from the seed) it starts
    with a missed first grasp to recover from. Records the expert's labels, executes
    them with noise (Expert.executed). Returns (success, steps, frames or None)."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    expert = Expert(env, noise=noise, rng=rng, fumble=bool(rng.random() < fumble))
    frames = {k: [] for k in ("base", "wrist", "mask.base", "mask.wrist", "state", "action")} if record else None
    success = False
    for t in range(env.max_steps):
        a = expert.act()
        if record:
            for cam in xarm_env.CAMERAS:
                frames[cam].append(obs[cam])
                frames[f"mask.{cam}"].append(info["masks"][cam])
            frames["state"].append(obs["state"])
            frames["action"].append(a)
        obs, _, terminated, truncated, info = env.step(expert.executed(a))
        if expert.fumble_missed is False:  # the fumble pinched the object: not kept
            break
        if info["is_success"]:
            success = True
            break
        if terminated or truncated:
            break
    return success, t + 1, frames



# ----------------------------------------------------------------------------
# Robot demonstrations on disk (LeRobot key names)
# ----------------------------------------------------------------------------
_progress = None  # episodes done, shared with collect_demos' progress bar


def _init_worker(counter):
    global _progress
    _progress = counter


def episode_record(frames, task, instruction, index, seed, success=True):
    """run_expert's recorded frames -> one episode in the LeRobot-style layout of the demo files."""
    T = len(frames["action"])
    return {"observation.images.base": np.stack(frames["base"]),
            "observation.images.wrist": np.stack(frames["wrist"]),
            "observation.masks.base": np.stack(frames["mask.base"]),
            "observation.masks.wrist": np.stack(frames["mask.wrist"]),
            "observation.state": np.stack(frames["state"]).astype(np.float32),
            "action": np.stack(frames["action"]).astype(np.float32),
            "episode_index": np.full(T, index, np.int64),
            "frame_index": np.arange(T, dtype=np.int64),
            "timestamp": (np.arange(T) / xarm_env.CONTROL_HZ).astype(np.float32),
            "task": np.array([task] * T), "language_instruction": np.array([instruction] * T),
            "success": np.array(success), "seed": np.array(seed)}


def _collect_task(job):
    """One task's demos, episode files first_index, first_index + 1, ...: the expert
    runs from `seed` on and its successful episodes are kept. Files already on disk
    are kept (resume). Returns the task, its kept seeds, and its episodes' states and
    actions (for the data set's statistics)."""
    task, first_index, n, seed, noise, fumble, image_size, out_dir = job
    env = xarm_env.make_env(task, image_size=image_size)
    s, out = seed, {"task": task, "seeds": [], "observation.state": [], "action": []}
    for k in range(n):
        path = os.path.join(out_dir, f"episode_{first_index + k:06d}.npz")
        if os.path.exists(path):
            ep = files.load_episode(path)
            if str(ep["task"][0]) != task:
                raise ValueError(f"{path} holds task {ep['task'][0]!r}, expected {task!r}: "
                                 f"delete {out_dir} and collect again")
            s = int(ep["seed"]) + 1
        else:
            while True:
                if s >= xarm_env.EVAL_SEED_OFFSET:  # demos never come from a held-out layout
                    raise ValueError(f"{task}: demo seeds reached the validation range ({xarm_env.EVAL_SEED_OFFSET})")
                ok, _, fr = run_expert(env, s, noise=noise, record=True, fumble=fumble)
                s += 1
                if ok:
                    break
            ep = episode_record(fr, task, env.instruction, first_index + k, s - 1)
            files.save_npz(path, **ep)
        out["seeds"].append(int(ep["seed"]))
        for key in ("observation.state", "action"):
            out[key].append(ep[key])
        if _progress is not None:
            with _progress.get_lock():
                _progress.value += 1
    env.close()
    return out


def collect_demos(out_dir="data/robot", episodes_per_task=200, tasks=xarm_env.TASKS, seed=0, noise=0.1,
                  image_size=xarm_env.IMAGE_SIZE, progress=True, workers=None, fumble=xarm_env.FUMBLE):
    """Run the experts and keep successful episodes as demos, one task per worker
    process (the result does not depend on `workers`). Resumes: episodes already on
    disk are kept. Seeds start at `seed` (training seeds; evaluation uses seeds from
    xarm_env.EVAL_SEED_OFFSET on, disjoint)."""
    import multiprocessing as mp
    from tqdm import tqdm
    if episodes_per_task < 1:
        raise ValueError(f"demos per task (--episodes-per-task) must be >= 1, got {episodes_per_task}")
    if not 0 <= seed < xarm_env.EVAL_SEED_OFFSET:
        raise ValueError(f"demo seeds start below the validation range [0, {xarm_env.EVAL_SEED_OFFSET}), got {seed}")
    os.makedirs(out_dir, exist_ok=True)
    meta_path = os.path.join(out_dir, "info.json")
    jobs = [(t, i * episodes_per_task, episodes_per_task, seed, noise, fumble, image_size, out_dir)
            for i, t in enumerate(tasks)]
    workers = max(1, min(len(jobs), workers or os.cpu_count() or 1))
    ctx = mp.get_context("spawn")  # a fresh process per worker: no inherited GL context
    counter = ctx.Value("i", 0)
    bar = tqdm(total=len(jobs) * episodes_per_task, desc="collect demos", disable=not progress)
    with ctx.Pool(workers, initializer=_init_worker, initargs=(counter,)) as pool:
        # Longest tasks first, so that the workers finish together.
        order = sorted(range(len(jobs)), key=lambda i: -xarm_env.MAX_STEPS[jobs[i][0]])
        pending = {i: pool.apply_async(_collect_task, (jobs[i],)) for i in order}
        while not all(r.ready() for r in pending.values()):
            time.sleep(0.2)
            bar.update(counter.value - bar.n)
        results = [pending[i].get() for i in range(len(jobs))]  # re-raises a worker's error
    bar.update(counter.value - bar.n)
    bar.close()
    kept_seeds = {r["task"]: r["seeds"] for r in results}
    stats = {}
    for k in ("observation.state", "action"):
        x = np.concatenate([a for r in results for a in r[k]])
        stats[k] = {"mean": x.mean(0).tolist(), "std": (x.std(0) + 1e-6).tolist(),
                    "min": x.min(0).tolist(), "max": x.max(0).tolist()}
    stats["observation.images"] = {"min": 0, "max": 255}
    n = len(jobs) * episodes_per_task
    files.write_json(meta_path, {
        "benchmark_version": xarm_env.BENCHMARK_VERSION, "fps": xarm_env.CONTROL_HZ, "image_size": image_size, "episodes": n, "tasks": list(tasks),
        "episodes_per_task": episodes_per_task, "seeds": kept_seeds, "action_noise": noise,
        "fumble": fumble, "fumble_tasks": [t for t in tasks if t in xarm_env.FUMBLE_TASKS],
        "features": {"observation.images.base": "uint8 (T,H,W,3)", "observation.images.wrist": "uint8 (T,H,W,3)",
                     "observation.masks.base": "bool (T,H,W)", "observation.masks.wrist": "bool (T,H,W)",
                     "observation.state": f"float32 (T,{xarm_env.STATE_DIM}): tcp xyz, yaw, gripper opening, joints 1-7, target xyz, target yaw, gripper command",
                     "action": "float32 (T,5): dx, dy, dz, dyaw, gripper in [-1,1]"},
        "stats": stats})
    return n


# ----------------------------------------------------------------------------
# Command line: --check and --collect
# ----------------------------------------------------------------------------
def check_experts(episodes, seed, tasks=xarm_env.TASKS, progress=True):
    from tqdm import tqdm
    result, step_times = {}, []
    for task in tasks:
        env = xarm_env.make_env(task)
        wins = 0
        for i in tqdm(range(episodes), desc=f"expert {task}", disable=not progress):
            t0 = time.perf_counter()
            ok, steps, _ = run_expert(env, seed + i)
            step_times.append((time.perf_counter() - t0) / steps)
            wins += ok
        result[task] = wins / episodes
        env.close()
    return result, 1000 * float(np.median(step_times))


def main(argv=None):
    p = argparse.ArgumentParser(description="Scripted experts: check them, or collect their demos.")
    p.add_argument("--check", action="store_true", help="run every task's expert and report success")
    p.add_argument("--collect", action="store_true", help="collect robot demos into <out>/robot")
    p.add_argument("--episodes", type=int, default=20, help="--check: episodes per task")
    p.add_argument("--episodes-per-task", type=int, default=200, help="--collect: demos per task")
    p.add_argument("--seed", type=int, default=None,
                   help=f"first seed (default: {xarm_env.EVAL_SEED_OFFSET} for --check, held out; 0 for --collect)")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated task names")
    p.add_argument("--out", default="data", help="--collect: data root")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    try:
        tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    if a.check:
        res, step_ms = check_experts(a.episodes, xarm_env.EVAL_SEED_OFFSET if a.seed is None else a.seed, tasks)
        print(f"{'task':<12}{'expert success':>16}")
        for t, r in res.items():
            print(f"{t:<12}{r:>16.2f}")
        print(f"median env step: {step_ms:.2f} ms")
        if a.json:
            print(json.dumps({"success": res, "step_ms": step_ms}))
    elif a.collect:
        t0 = time.time()
        n = collect_demos(os.path.join(a.out, "robot"), a.episodes_per_task, tasks, seed=a.seed or 0)
        print(f"{n} demos in {time.time() - t0:.1f} s")
    else:
        p.error("choose --check or --collect")


if __name__ == "__main__":
    sys.exit(main())
