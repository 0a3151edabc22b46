"""Evaluation: the paper's experiments at CPU scale (Experiments; Tables 1, 2, 3, 5
and Figure 4, numbered as in the paper), side by side for fast / joint / lawa.

  python evaluate.py                               # Table 1: success per task, 95% intervals,
                                                   #   and where each first grasp went
  python evaluate.py --split test --episodes 50    # the same on the test seeds (final tables only)
  python evaluate.py --perturb all                 # Table 2: zero-shot robustness
  python evaluate.py --latent-intervention all     # Table 3: Gaussian, shuffle, the oracle (clean, noised)
  python evaluate.py --latency                     # Table 5: per-chunk latency, interleaved
  python evaluate.py --imagine                     # Figure 4 attention + imagined intentions
  python evaluate.py --compare A.json@mode=lawa B.json@mode=fast   # paired difference, same episodes

Outputs go to runs/eval/ (eval_info.json, results.md, success.png, videos/).
experiments/ holds the study (every table, trained and evaluated) and diagnostics
beside the paper's tables; they import this file, never the other way round.
"""
import argparse
import json
import math
import os
import sys
import time
import warnings

import numpy as np
import torch

import experts
import files
import stats
import tokenizer as tok
import train
import wam
import xarm_env

DEFAULT_EPISODES = 20  # per mode and task
NUM_ENVS = 50          # episodes side by side (--num-envs): the fastest of 8, 16, 25, 50 here
WORKERS = 2            # processes stepping the environments (--workers): 2 beat 0 and 4 here (2 cores)
EXEC_STEPS = 2         # actions executed per predicted chunk of 8 (receding horizon: re-plan often, for the fine tasks)


# ----------------------------------------------------------------------------
# Rollouts: N environments side by side, one batched policy call per chunk
# ----------------------------------------------------------------------------
# CPU kernels pick their algorithm by the number of rows: a convolution at batch 1,
# a matrix product of 1-3 rows, or the last rows of a batch that is not a multiple of 4
# sum in another order than the rest, and a closed loop amplifies that 1e-6 into
# another episode. Every policy call therefore pads its batch to a multiple of
# ROW_BLOCK rows (copies of its last row): then the kernels measured here give a row
# the same bits at any batch size and any position in it (tests/test_batched_eval.py),
# so an episode's outcome does not depend on which episodes share its batch.
ROW_BLOCK = 4


def _env_command(envs, options, slot, cmd):
    """(task, "reset", seed), (task, "step", action) or (task, "future", (horizon, stride))
    for the env of (slot, task), made on first use and kept in `envs` -> what the rollout
    loop reads. "future" is Table 3's oracle look-ahead: an expert built from the live
    scene (`Expert.from_scene`: nothing carried over from earlier steps), run noise-free."""
    task, kind, arg = cmd
    if (slot, task) not in envs:
        envs[slot, task] = xarm_env.make_env(task, masks=False, **options)
    env = envs[slot, task]
    if kind == "future":  # the env is left as it was
        return {"future": experts.expert_future(env, experts.Expert.from_scene(env), *arg)}
    if kind == "reset":
        obs, _ = env.reset(seed=arg)
        success, unstable, truncated = False, False, False
    else:
        obs, _, _, truncated, info = env.step(arg)
        success, unstable = bool(info["is_success"]), bool(info.get("unstable"))
    return {"obs": obs, "success": success, "unstable": unstable, "truncated": bool(truncated),
            "grasp": env.grasp_target(), "stage": env.tower_stage() if task == "tower" else None,
            "render_s": env.render_seconds}


def _release(envs, task):
    for key in [k for k in envs if k[1] == task]:
        envs.pop(key).close()


def _env_worker(conn, options):
    """A worker process: answers lists of (slot, command) for its envs; ("release", task)
    closes that task's envs; None ends it."""
    torch.set_num_threads(1)
    envs = {}
    try:
        while (msg := conn.recv()) is not None:
            if msg[0] == "release":
                _release(envs, msg[1])
            else:
                conn.send([(i, _env_command(envs, options, i, c)) for i, c in msg])
    finally:
        for env in envs.values():
            env.close()


class EnvPool:
    """Environments by slot (one per slot and task, made on first use), stepped in this
    process (workers = 0) or in `workers` processes, slot i in process i % workers.
    run({slot: (task, kind, arg)}) returns {slot: result}; a result does not depend on
    where its env lives. One pool serves every task and mode of an evaluation."""

    def __init__(self, workers=0, **options):
        self.workers, self.options, self.conns, self.procs, self.envs = workers, options, [], [], {}
        if workers:
            import multiprocessing as mp
            ctx = mp.get_context("spawn")  # a fresh process: no inherited GL context
            for _ in range(workers):
                a, b = ctx.Pipe()
                p = ctx.Process(target=_env_worker, args=(b, options), daemon=True)
                p.start()
                self.conns.append(a)
                self.procs.append(p)

    def run(self, cmds):
        if not self.workers:
            return {i: _env_command(self.envs, self.options, i, c) for i, c in cmds.items()}
        parts = [[(i, c) for i, c in cmds.items() if i % self.workers == w] for w in range(self.workers)]
        for conn, part in zip(self.conns, parts):
            if part:
                conn.send(part)
        return {i: r for conn, part in zip(self.conns, parts) if part for i, r in conn.recv()}

    def release(self, task):
        """Close a task's envs (each holds a renderer) once its episodes are done."""
        _release(self.envs, task)
        for conn in self.conns:
            conn.send(("release", task))

    def close(self):
        for env in self.envs.values():
            env.close()
        self.envs = {}
        for conn in self.conns:
            conn.send(None)
        for p in self.procs:
            p.join(timeout=10)
        self.conns, self.procs = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def policy_chunks(model, observations, generators, latent_hook=None, latent=None, latent_tau=0.0):
    """One batched policy call: a list of observations -> action chunks (n, H, A).
    Row i's noise comes from generators[i]; the batch is padded to a multiple of ROW_BLOCK.
    latent: (n, F, L, d_q) latent actions shown in place of the imagined ones (the oracle),
    at flow time latent_tau (0: clean; None: noised along the action's schedule; wam.sample)."""
    n = len(observations)
    pad = -n % ROW_BLOCK
    rows = observations + [observations[-1]] * pad
    gens = list(generators) + [torch.Generator().manual_seed(0) for _ in range(pad)]
    obs = {k: np.stack([o[k] for o in rows]) for k in ("base", "wrist", "state")}
    hook = latent_hook(gens) if latent_hook is not None else None
    if latent is not None:
        latent = torch.cat([latent, latent[-1:].expand(pad, *latent.shape[1:])])
    return model.predict_action_chunk(obs, [o["instruction"] for o in rows], generator=gens, latent_hook=hook,
                                      latent=latent, latent_tau=latent_tau)[:n]


class Episode:
    """One closed-loop episode's state in a slot of the pool."""

    def __init__(self, task, seed, first, record):
        self.task, self.seed, self.record = task, seed, record
        self.generator = torch.Generator().manual_seed(seed)  # the policy's noise: the episode's own
        self.obs, self.start, self.grasp = first["obs"], first["grasp"], first["grasp"]
        self.queue, self.frames, self.t = [], [], 0
        self.close_xy, self.moved, self.grip = None, 0.0, -1.0  # grasp diagnostics; the env resets the gripper open
        self.stage = first["stage"]  # tower: the most placements that ever stood (None for other tasks)
        self.success, self.unstable = False, False

    def next_action(self):
        action = self.queue.pop(0)
        if self.record:
            self.frames.append(np.concatenate([self.obs["base"], self.obs["wrist"]], 1))
        if self.close_xy is None and action[4] > 0 >= self.grip:  # the first closing of the gripper; state[:3]: tool centre
            self.close_xy = float(np.linalg.norm(self.obs["state"][:2] - self.grasp[:2]))
        self.grip = action[4]
        return action

    def observe(self, r):
        """Take one step's result; True when the episode has ended."""
        self.t += 1
        self.obs, self.grasp = r["obs"], r["grasp"]
        # How far the grasp target has been carried: lifted (objects) or pulled (the handle, in xy: the cabinet turns).
        d = r["grasp"] - self.start
        self.moved = max(self.moved, float(np.linalg.norm(d[:2]) if self.task == "drawer" else abs(d[2])))
        if r["stage"] is not None:
            self.stage = max(self.stage, r["stage"])
        if r["unstable"]:
            warnings.warn(f"{self.task} seed {self.seed}: physics went unstable; counted as a failure")
            self.unstable = True
        self.success = r["success"] and not r["unstable"]
        done = r["unstable"] or r["success"] or r["truncated"]
        if done and self.record:
            self.frames.append(np.concatenate([self.obs["base"], self.obs["wrist"]], 1))
        return done

    def result(self):
        # close_xy_mm: horizontal distance from the tool centre to the grasp target when the
        # gripper first closes (None: it never closed); moved_mm: how far the target rose
        # (the handle: how far it was pulled). They say where a failure happened.
        return {"success": self.success, "steps": self.t, "unstable": self.unstable,
                "frames": self.frames if self.record else None,
                "close_xy_mm": None if self.close_xy is None else round(1000 * self.close_xy, 1),
                "moved_mm": round(1000 * self.moved, 1), "stage": self.stage,
                "end_mm": [round(1000 * float(v), 1) for v in self.obs["state"][:3]]}  # where the tool centre stopped


def rollouts(model, task, seeds, perturbation="none", severity=1.0, latent_hook=None, record=(),
             exec_steps=EXEC_STEPS, num_envs=None, workers=0, timing=None, on_done=None, pool=None, oracle=None,
             oracle_tau=0.0):
    """Closed-loop episodes of one task from `seeds`, `num_envs` at a time. All live
    episodes share one policy call per chunk; an ended episode's slot takes the next
    seed at the next chunk boundary. Each episode's outcome depends only on its seed
    (its layout, and its policy noise from a generator seeded by it), not on N or on
    `workers`. latent_hook: generators -> hook (Table 3). oracle: base-camera futures
    (n, F+1, H, W, 3) uint8 -> latent actions (n, F, L, d_q), shown to the policy in place
    of its own at flow time oracle_tau (Table 3's oracle rows; see oracle_latents). record:
    seeds to keep frames of. timing: a dict that collects policy / env / render (/ oracle) seconds. pool: an EnvPool
    of this perturbation to reuse (else one is made and closed). Returns results in
    the order of `seeds`."""
    seeds, n = list(seeds), max(1, min(num_envs or NUM_ENVS, len(seeds)))
    own = pool is None
    pool = EnvPool(workers, perturbation=perturbation, severity=severity) if own else pool
    slots, pending, results = [None] * n, list(seeds), {}
    clock = timing if timing is not None else {}
    render0 = {}  # each slot's env's render_seconds at its last result: the clock adds the difference

    def count_render(i, r):
        clock["render_s"] = clock.get("render_s", 0.0) + r["render_s"] - render0.get(i, 0.0)
        render0[i] = r["render_s"]

    try:
        while pending or any(slots):
            # Chunk boundary: every live episode has executed its chunk; free slots refill.
            free = {i: (task, "reset", pending.pop(0)) for i in range(n) if slots[i] is None and pending}
            t0 = time.perf_counter()
            for i, r in pool.run(free).items():
                slots[i] = Episode(task, free[i][2], r, free[i][2] in record)
                count_render(i, r)
            t1 = time.perf_counter()
            live = [i for i in range(n) if slots[i] is not None]
            latent = None
            if oracle is not None:  # the expert's look-ahead and its tokenization, outside the policy's time
                cfg = model.cfg
                futures = pool.run({i: (task, "future", (cfg.horizon, cfg.video_stride)) for i in live})
                latent = oracle(np.stack([futures[i]["future"] for i in live]))
            t_oracle = time.perf_counter()
            chunks = policy_chunks(model, [slots[i].obs for i in live], [slots[i].generator for i in live], latent_hook,
                                   latent, oracle_tau)
            t2 = time.perf_counter()
            for i, chunk in zip(live, chunks):
                slots[i].queue = list(chunk[:exec_steps])
            for _ in range(exec_steps):
                step = {i: (task, "step", slots[i].next_action()) for i in live if slots[i] is not None}
                for i, r in pool.run(step).items():
                    count_render(i, r)
                    if slots[i].observe(r):
                        results[slots[i].seed] = slots[i].result()
                        if on_done is not None:
                            on_done(results[slots[i].seed])
                        slots[i] = None
            t3 = time.perf_counter()
            clock["policy_s"] = clock.get("policy_s", 0.0) + t2 - t_oracle
            if oracle is not None:
                clock["oracle_s"] = clock.get("oracle_s", 0.0) + t_oracle - t1
            clock["env_s"] = clock.get("env_s", 0.0) + (t1 - t0) + (t3 - t2)
            clock["policy_calls"] = clock.get("policy_calls", 0) + 1
            clock["policy_rows"] = clock.get("policy_rows", 0) + len(live)
    finally:
        if own:
            pool.close()
        else:
            pool.release(task)
    return [results[s] for s in seeds]


def rollout(model, task, seed, perturbation="none", severity=1.0, latent_hook=None, record=False,
            exec_steps=EXEC_STEPS):
    """One closed-loop episode (rollouts() with one seed)."""
    return rollouts(model, task, [seed], perturbation, severity, latent_hook, (seed,) if record else (),
                    exec_steps, num_envs=1)[0]


def oracle_latents(tokenizer):
    """Table 3's oracle: the frozen tokenizer's codebook embeddings of the expert's
    future, as train.latent_targets makes the policy's targets: (n, F+1, H, W, 3) uint8
    -> (n, F, L, d_q)."""
    def encode(frames):
        return tokenizer.encode(tok.frames_to_float(frames))[1]
    return encode


# Table 3's rows beside the unperturbed one: the paper's two, then the expert's true future
# given clean (oracle) or on the forward path at the action's flow time (oracle_noised).
INTERVENTIONS = ("gaussian", "shuffle", "oracle", "oracle_noised")
ORACLE_TAU = {"oracle": 0.0, "oracle_noised": None}


def latent_hooks(cfg, sigma=1.0):
    """Table 3's inputs: {name: (generators, one per row -> hook on the model-visible latent) or None}."""
    return {"unperturbed": None, "gaussian": lambda gens: wam.gaussian_latent_hook(sigma, gens),
            "shuffle": lambda gens: wam.shuffle_latent_hook(cfg, gens)}


def write_video(path, frames, fps=10, scale=4):
    """mp4 (mp4v) that OpenCV reads back, written atomically."""
    import cv2
    h, w = frames[0].shape[:2]
    with files.atomic_path(path) as tmp:
        vw = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w * scale, h * scale))
        for f in frames:
            vw.write(cv2.resize(f, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)[..., ::-1])
        vw.release()


def write_stills(path, frames, n=6, scale=2):
    """A PNG strip of `n` evenly spaced frames (first and last included), for a README
    or a quick look without a video player; written atomically."""
    import cv2
    pick = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    gap = np.full((frames[0].shape[0], 2, 3), 255, np.uint8)  # a white line between frames
    strip = np.concatenate([x for i in pick for x in (frames[i], gap)][:-1], 1)
    strip = cv2.resize(strip, (strip.shape[1] * scale, strip.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    with files.atomic_path(path) as tmp:
        cv2.imwrite(tmp, strip[..., ::-1])


def file_hash(path):
    """First 16 hex digits of a file's SHA-256: which checkpoint a result came from."""
    import hashlib
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def policy_from(path):
    """The EMA policy of a checkpoint; it keeps the checkpoint's path and hash in .source
    (for the result files, and to find the tokenizer it was trained on)."""
    model, state = train.load_policy(path)
    if not state.get("done"):
        print(f"warning: {path} is from an unfinished run; evaluating it anyway", file=sys.stderr)
    model.source = {"path": os.path.abspath(path), "sha256": file_hash(path), "done": bool(state.get("done"))}
    return model


def find_policies(runs, modes):
    """{mode: EMA policy} from <runs>/<mode>/ckpt.pt (see policy_from)."""
    found = {}
    for m in modes:
        path = os.path.join(runs, m, "ckpt.pt")
        if os.path.exists(path):
            model = policy_from(path)
            if model.cfg.mode != m:
                raise ValueError(f"checkpoint {path} is a {model.cfg.mode!r} model, expected {m!r}")
            found[m] = model
    if not found:
        raise FileNotFoundError(f"no trained policy under {runs}/{{{','.join(modes)}}}/ckpt.pt; "
                                f"train one with: python train.py --mode lawa")
    return found


def evaluate_success(models, tasks, episodes, seed0, perturbation="none", severity=1.0, latent_hook=None,
                     videos_dir=None, videos_per=1, desc="eval", exec_steps=EXEC_STEPS, num_envs=None, workers=WORKERS,
                     timing=None, oracle=None, oracle_tau=0.0):
    """Every (mode, task, episode), episodes of a task `num_envs` at a time. latent_hook
    and oracle (Table 3) apply to LAWA only. Returns per-episode records, in (mode, task,
    seed) order."""
    from tqdm import tqdm
    records = []
    bar = tqdm(total=len(models) * len(tasks) * episodes, desc=desc, dynamic_ncols=True)
    wins = [0, 0]

    def done(r):
        wins[0], wins[1] = wins[0] + r["success"], wins[1] + 1
        bar.update(1)
        bar.set_postfix(success=f"{wins[0] / wins[1]:.2f}")

    with EnvPool(workers, perturbation=perturbation, severity=severity) as pool:
        for mode, model in models.items():
            hook, given = (latent_hook, oracle) if mode == "lawa" else (None, None)
            for task in tasks:
                seeds = [seed0 + i for i in range(episodes)]
                recorded = seeds[:videos_per] if videos_dir is not None else []
                results = rollouts(model, task, seeds, perturbation, severity, hook, recorded, exec_steps, num_envs,
                                   timing=timing, on_done=done, pool=pool, oracle=given, oracle_tau=oracle_tau)
                records += _records(mode, task, seeds, results, recorded, videos_dir, perturbation)
    bar.close()
    return records


def _records(mode, task, seeds, results, recorded, videos_dir, perturbation):
    """rollouts' results as eval_info.json records; the recorded episodes' videos and stills written."""
    records = []
    for seed, r in zip(seeds, results):
        if seed in recorded:
            os.makedirs(videos_dir, exist_ok=True)
            tag = "" if perturbation == "none" else f"_{perturbation}"
            name = os.path.join(videos_dir, f"{mode}_{task}{tag}_seed{seed}")
            write_video(name + ".mp4", r["frames"])
            write_stills(name + ".png", r["frames"])
        records.append({"mode": mode, "task": task, "seed": seed, "success": bool(r["success"]),
                        "steps": r["steps"], "unstable": r["unstable"], "perturbation": perturbation,
                        "close_xy_mm": r["close_xy_mm"], "moved_mm": r["moved_mm"], "stage": r["stage"],
                        "end_mm": r["end_mm"]})
    return records


def rate(successes):
    """Success (%) of a list of booleans, its count and 95% Wilson interval."""
    return {"pc_success": 100 * float(np.mean(successes)), "n": len(successes),
            "ci95": [100 * x for x in stats.wilson_interval(sum(successes), len(successes))]}


def aggregate(records):
    """{mode: {task: rate, average: rate}} in the manner of LeRobot's eval_info."""
    out = {}
    for mode in dict.fromkeys(r["mode"] for r in records):
        rs = [r for r in records if r["mode"] == mode]
        out[mode] = {t: rate([r["success"] for r in rs if r["task"] == t]) for t in dict.fromkeys(r["task"] for r in rs)}
        out[mode]["average"] = rate([r["success"] for r in rs])
    return out


def table(records, title, carried_mm=20.0):
    """Success per mode and task with the 95% interval of the average, and where each
    first grasp went: the median horizontal miss (mm) when the gripper first closed and
    the share of episodes whose target was carried at least `carried_mm` (lifted; the
    handle pulled)."""
    agg, tasks = aggregate(records), list(dict.fromkeys(r["task"] for r in records))
    lines = [f"### {title}", "", "| mode | " + " | ".join(tasks) + " | average [95% CI] | first grasp: "
             + " / ".join(tasks) + " |", "|---|" + "---|" * (len(tasks) + 2)]
    for mode, per in agg.items():
        grasp = []
        for task in tasks:
            rs = [r for r in records if r["mode"] == mode and r["task"] == task]
            miss = [r["close_xy_mm"] for r in rs if r["close_xy_mm"] is not None]
            carried = 100 * np.mean([r["moved_mm"] >= carried_mm for r in rs])
            grasp.append((f"{np.median(miss):.0f} mm" if miss else "never closed") + f", {carried:.0f}%")
        a = per["average"]
        lines.append(f"| {mode} | " + " | ".join(f"{per[t]['pc_success']:.1f}" for t in tasks)
                     + f" | {a['pc_success']:.1f} [{a['ci95'][0]:.1f}, {a['ci95'][1]:.1f}] | " + "; ".join(grasp) + " |")
    lines.append(f"\nSuccess (%), {per[tasks[0]]['n']} held-out episodes per task and mode. First grasp: the median "
                 f"distance (tool centre to target, horizontal) when the gripper first closed; the share of episodes "
                 f"whose target rose (the drawer handle: was pulled) at least {carried_mm:.0f} mm.")
    if "tower" in tasks:  # the multi-stage task's partial progress: the first placement stood at some step
        stood = lambda m: 100 * np.mean([(r.get("stage") or 0) >= 1 for r in records if r["mode"] == m and r["task"] == "tower"])
        lines.append("Tower: episodes whose first placement (green on red) stood at some step: "
                     + ", ".join(f"{m} {stood(m):.0f}%" for m in agg) + ".")
    lines.append("")
    return "\n".join(lines)


def bar_chart(agg, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tasks = [t for t in next(iter(agg.values()))]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    w = 0.8 / len(agg)
    for i, (mode, per) in enumerate(agg.items()):
        x = np.arange(len(tasks)) + i * w
        v = [per[t]["pc_success"] for t in tasks]
        lo = [per[t]["pc_success"] - per[t]["ci95"][0] for t in tasks]
        hi = [per[t]["ci95"][1] - per[t]["pc_success"] for t in tasks]
        ax.bar(x, v, w, yerr=[lo, hi], capsize=2, label=mode)
    ax.set_xticks(np.arange(len(tasks)) + w * (len(agg) - 1) / 2, tasks)
    ax.set_ylabel("success (%)"), ax.set_ylim(0, 105), ax.legend(), ax.grid(axis="y", alpha=0.3)
    files.save_figure(fig, path)


# ----------------------------------------------------------------------------
# Latency (Table 5)
# ----------------------------------------------------------------------------
def measure_latency(fns, n=30, warmup=5, sync=lambda: None):
    """Median wall time (ms) of each callable, calls interleaved round-robin after warm-up
    (which also absorbs torch.compile's first calls); sync() waits for a GPU."""
    times = {k: [] for k in fns}
    for i in range(warmup + n):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            sync()
            dt = time.perf_counter() - t0
            if i >= warmup:
                times[k].append(dt)
    return {k: 1000 * float(np.median(v)) for k, v in times.items()}


def chunk_flops(fn):
    """Floating-point operations of one call (matmuls, convolutions and attention, as
    torch's FlopCounterMode counts them): hardware-independent, unlike milliseconds."""
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def latency_models(runs, device="cpu"):
    """Each mode's policy from <runs>/<mode>/ckpt.pt, or at random init where none exists
    or `runs` is None (latency does not depend on the weights); loaded once for every row
    of Table 5."""
    vocab = train.instruction_vocabulary()
    models, source = {}, {}
    for mode in wam.MODES:
        path = os.path.join(runs or "", mode, "ckpt.pt")
        if runs and os.path.exists(path):
            models[mode], source[mode] = train.load_policy(path, device)[0], path
        else:
            torch.manual_seed(0)
            wcfg = train.model_configs(train.TrainConfig(mode=mode), vocab)[1]
            models[mode], source[mode] = wam.WorldActionModel(wcfg).to(device).eval(), "random init"
    return models, source


def latency(models, n=30, batch=1, compiled=False):
    """End to end (observation in, action chunk out) for `batch` environments at once.
    compiled: torch.compile each model's denoising step (the same computation, fused into
    fewer kernels; its compile time is not counted), put back to eager afterwards."""
    env = xarm_env.make_env("pick_place")
    obs, _ = env.reset(seed=xarm_env.EVAL_SEED_OFFSET)
    env.close()
    instruction = obs["instruction"]
    obs = {k: np.stack([obs[k]] * batch) for k in ("base", "wrist", "state")}
    on_cuda = next(next(iter(models.values())).parameters()).is_cuda
    sync = torch.cuda.synchronize if on_cuda else (lambda: None)
    if compiled:
        for model in models.values():
            model.denoise_step = torch.compile(model.denoise_step, dynamic=False)
    try:
        fns = {m: (lambda mdl: (lambda: mdl.predict_action_chunk(obs, instruction)))(mdl) for m, mdl in models.items()}
        res = {f"{m}_ms": v for m, v in measure_latency(fns, n=n, sync=sync).items()}
        # Where the time goes: o_t is encoded once per chunk (its K/V cached), then every
        # denoising step runs the branches' tokens through the joint layers.
        encode = {m: (lambda mdl, x: (lambda: mdl.encode_observation(*x)))(mdl, mdl.preprocess(obs, instruction))
                  for m, mdl in models.items()}
        steps = {m: 1 if mdl.cfg.action_regression else mdl.cfg.denoise_steps for m, mdl in models.items()}
        for m, v in measure_latency(encode, n=n, sync=sync).items():
            res[f"{m}_obs_ms"] = v
            res[f"{m}_step_ms"] = (res[f"{m}_ms"] - v) / steps[m]
        if not compiled:  # FlopCounterMode does not see inside a compiled graph
            res.update({f"{m}_gflop": chunk_flops(fn) / 1e9 for m, fn in fns.items()})
            for m, fn in fns.items():  # torch operators launched from Python: each pays the per-call overhead
                res[f"{m}_step_ops"] = round((operator_calls(fn) - operator_calls(encode[m])) / steps[m], 1)
    finally:
        for model in models.values():
            model.__dict__.pop("denoise_step", None)  # the class's eager method again
    return res


def operator_calls(fn):
    """Top-level torch operators one call of fn dispatches (what per-operation overhead multiplies)."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        fn()
    return sum(1 for e in prof.events() if e.cpu_parent is None and e.name.startswith("aten::"))


# ----------------------------------------------------------------------------
# Looking inside: imagined intentions and action-to-vision attention (Figure 4)
# ----------------------------------------------------------------------------
@torch.no_grad()
def imagined_intentions(lawa, tokenizer, out_dir, tasks, seed):
    """LAWA's predicted latents, decoded by the tokenizer's forward and mask decoders
    from o_t onwards (each imagined frame feeds the next), beside the real frames the
    policy then saw: a video and a still per task."""
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for task in tasks:
        env = xarm_env.make_env(task)
        obs, _ = env.reset(seed=seed)
        g = torch.Generator().manual_seed(seed)
        frames = []
        for _ in range(env.max_steps // lawa.cfg.horizon):
            actions, out = lawa.predict_action_chunk(obs, obs["instruction"], return_all=True, generator=g)
            prev = tok.frames_to_float(obs["base"])[None]
            imagined = []
            for k in range(lawa.cfg.video_frames):
                prev, mask = tokenizer.decode(prev, out["latent"][:, k])
                imagined.append((prev, mask))
            real = []
            for a in actions[0]:  # execute the whole chunk to compare with its imagination
                obs, _, term, trunc, info = env.step(a)
                real.append(obs["base"])
            for k, (im, mask) in enumerate(imagined):
                r = real[lawa.cfg.video_stride * (k + 1) - 1]
                i = (im[0].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
                m = (np.repeat(mask[0].numpy()[..., None], 3, -1) * 255).astype(np.uint8) if mask is not None \
                    else np.zeros_like(i)
                frames.append(np.concatenate([r, i, m], 1))
            if info["is_success"] or term or trunc:
                break
        env.close()
        path = os.path.join(out_dir, f"imagine_{task}.mp4")
        write_video(path, frames, fps=5)
        # The first three chunks as a still: one column per future frame, rows real /
        # imagined / mask (each frame of `frames` is those three side by side).
        cols = [np.concatenate(np.split(f, 3, axis=1), 0) for f in frames[:3 * lawa.cfg.video_frames]]
        write_stills(path[:-4] + ".png", cols, n=len(cols))
        written += [path, path[:-4] + ".png"]
    return written


def expert_state(task, seed, steps=10):
    """The observation a few steps into an episode driven by the scripted expert, once the
    arm is moving: one state, the same for every policy shown on it (Figure 4)."""
    env = xarm_env.make_env(task)
    obs, _ = env.reset(seed=seed)
    expert = experts.Expert(env)
    for _ in range(steps):
        obs, *_ = env.step(expert.act())
    env.close()
    return obs


@torch.no_grad()
def attention_row(model, tasks, seed):
    """Figure 4, one policy: the action tokens' last-layer attention over the base-camera
    tokens (the first 16 obs tokens) at each task's expert_state, laid over the image.
    Returns (64, 64 * len(tasks), 3) uint8."""
    import cv2
    row = []
    for task in tasks:
        obs = expert_state(task, seed)
        g = torch.Generator().manual_seed(seed)  # seeded, so the map is the same on every run
        _, out = model.predict_action_chunk(obs, obs["instruction"], return_all=True, need_weights=True, generator=g)
        w = out["attention"][0]                                   # (h, S_q, S_obs + S_q)
        n_act, n_tok = model.cfg.horizon, model.cfg.frame_tokens
        att = w[:, -n_act:, :n_tok].mean((0, 1))                  # action rows, base-camera columns
        side = int(math.isqrt(n_tok))
        heat = cv2.resize((att / att.max()).view(side, side).numpy(), (64, 64), interpolation=cv2.INTER_CUBIC)
        color = cv2.applyColorMap((np.clip(heat, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
        row.append((0.55 * obs["base"] + 0.45 * color).astype(np.uint8))
    return np.concatenate(row, 1)


def write_attention(rows, path):
    """Figure 4: attention rows (one per policy, top to bottom) as one image, 3x enlarged."""
    import cv2
    img = np.concatenate(rows, 0)
    files.save_image(path, cv2.resize(img, (img.shape[1] * 3, img.shape[0] * 3), interpolation=cv2.INTER_NEAREST))
    return path


def attention_maps(models, out_dir, tasks, seed):
    """Figure 4 for Fast-WAM (top) and LAWA (bottom), on the same expert-driven states."""
    rows = [attention_row(models[m], tasks, seed) for m in ("fast", "lawa") if m in models]
    if not rows:
        return []
    os.makedirs(out_dir, exist_ok=True)
    return [write_attention(rows, os.path.join(out_dir, "attention.png"))]


# ----------------------------------------------------------------------------
# Command line: one function per table, chosen by the flag that names it
# ----------------------------------------------------------------------------
def table5(a, out):
    """Table 5: per-chunk latency at batch 1 and at --latency-batch (the evaluation's
    batch, --num-envs), eager (and compiled with --compile)."""
    res = {}
    models, source = latency_models(a.runs, a.device)
    for batch in sorted({1, a.latency_batch}):
        for compiled in ((False, True) if a.compile else (False,)):
            key = f"b{batch}" + ("_compiled" if compiled else "")
            try:
                res[key] = latency(models, a.latency_chunks, batch, compiled)
            except Exception as e:  # torch.compile needs a working C++ toolchain; the eager rows stand alone
                if not compiled:
                    raise
                print(f"warning: torch.compile failed ({type(e).__name__}: {str(e).splitlines()[0][:200]}); "
                      f"no compiled row", file=sys.stderr)
            else:
                for m in wam.MODES:
                    res[key][f"{m}_ms_per_env"] = res[key][f"{m}_ms"] / batch
    print(f"| setting ({a.device}) | fast ms | joint ms | lawa ms | LAWA/Joint (paper 0.571) | LAWA/Fast (paper 1.72) | "
          "ms per env (fast / joint / lawa) | per mode: o_t ms, ms and torch operators per denoising step |\n"
          "|---|---|---|---|---|---|---|---|")
    for key, r in res.items():
        r["lawa_joint"], r["lawa_fast"] = r["lawa_ms"] / r["joint_ms"], r["lawa_ms"] / r["fast_ms"]
        parts = "; ".join(f"{m} {r[m + '_obs_ms']:.1f}, {r[m + '_step_ms']:.2f}, {r.get(m + '_step_ops', 'compiled')}"
                          for m in wam.MODES)
        per_env = " / ".join(f"{r[m + '_ms_per_env']:.1f}" for m in wam.MODES)
        print(f"| {key} | {r['fast_ms']:.1f} | {r['joint_ms']:.1f} | {r['lawa_ms']:.1f} | {r['lawa_joint']:.3f} | "
              f"{r['lawa_fast']:.3f} | {per_env} | {parts} |")
        if "fast_gflop" in r:  # compute: hardware-independent, unlike the milliseconds
            print(f"| {key}: GFLOP per chunk | {r['fast_gflop']:.3f} | {r['joint_gflop']:.3f} | {r['lawa_gflop']:.3f} | "
                  f"{r['lawa_gflop'] / r['joint_gflop']:.3f} | {r['lawa_gflop'] / r['fast_gflop']:.3f} | | |")
    print("weights: " + ", ".join(f"{m} {s}" for m, s in source.items()))
    files.write_json(os.path.join(out, "latency.json"), res)
    return res


def figure4(a, out):
    """Figure 4 (attention maps), with LAWA's imagined intentions decoded beside them."""
    models = find_policies(a.runs, a.modes)
    written = []
    if "lawa" in models:
        path = os.path.join(a.runs, "lawa", "ckpt.pt")
        tokenizer = train.load_tokenizer(train.policy_tokenizer(path, files.load_checkpoint(path)))
        written += imagined_intentions(models["lawa"], tokenizer, os.path.join(out, "imagine"), a.tasks, a.seed)
    written += attention_maps(models, os.path.join(out, "imagine"), a.tasks, a.seed)
    for path in written:
        print("wrote", path)
    return {"written": written}


def intervention_rows(model, tasks, episodes, seed0, rows, sigma=1.0, **rollout):
    """Table 3's rollouts: one LAWA policy on the same seeds for each row ("unperturbed"
    or one of INTERVENTIONS). Returns its records (each naming its row) and {row: SR %}."""
    hooks = latent_hooks(model.cfg, sigma)
    oracle = None
    if set(rows) & set(ORACLE_TAU):  # the tokenizer the policy was trained on, found beside it
        path = model.source["path"]
        oracle = oracle_latents(train.load_tokenizer(train.policy_tokenizer(path, files.load_checkpoint(path))))
    records, summary = [], {}
    for name in rows:
        recs = evaluate_success({"lawa": model}, tasks, episodes, seed0, latent_hook=hooks.get(name),
                                desc=f"lawa {name}", oracle=oracle if name in ORACLE_TAU else None,
                                oracle_tau=ORACLE_TAU.get(name, 0.0), **rollout)
        for r in recs:
            r["intervention"] = name
        records += recs
        summary[name] = aggregate(recs)["lawa"]["average"]["pc_success"]
    return records, summary


def perturbation_rows(models, tasks, episodes, seed0, perturbations, severity=1.0, **rollout):
    """Table 2's rollouts: every mode under each perturbation, on the same seeds.
    Returns the records and {mode: {perturbation: SR %, "total": SR % over all}}."""
    records, summary = [], {}
    for x in perturbations:
        recs = evaluate_success(models, tasks, episodes, seed0, x, severity, desc=f"perturb {x}", **rollout)
        records += recs
        for mode, per in aggregate(recs).items():
            summary.setdefault(mode, {})[x] = per["average"]["pc_success"]
    for mode in summary:
        summary[mode]["total"] = 100 * float(np.mean([r["success"] for r in records if r["mode"] == mode]))
    return records, summary


def table3(a, out):
    """Table 3: LAWA unperturbed, with its model-visible latent state perturbed (Gaussian,
    shuffle), and given the expert's true future latents instead (oracle), on the same seeds."""
    models = find_policies(a.runs, a.modes)
    if "lawa" not in models:
        raise FileNotFoundError(f"--latent-intervention needs a lawa policy at {a.runs}/lawa/ckpt.pt")
    lawa = {"lawa": models["lawa"]}
    records, summary = intervention_rows(lawa["lawa"], a.tasks, a.episodes, a.seed,
                                         ["unperturbed"] + a.latent_intervention, a.sigma, **rollout_args(a))
    md = ("### Latent-action interventions (Table 3)\n\n| input | SR (%) |\n|---|---|\n"
          + "".join(f"| {k} | {v:.1f} |\n" for k, v in summary.items()))
    return write_rollouts(a, out, "intervention_" + "_".join(a.latent_intervention), records, summary, md, lawa)


def table2(a, out):
    """Table 2: zero-shot robustness to the perturbations."""
    models = find_policies(a.runs, a.modes)
    records, summary = perturbation_rows(models, a.tasks, a.episodes, a.seed, a.perturb, a.severity,
                                         videos_dir=os.path.join(out, "videos"), videos_per=min(a.videos, 1),
                                         **rollout_args(a))
    cols = a.perturb + ["total"]
    md = ("### Zero-shot robustness (Table 2)\n\n| mode | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols)
          + "\n" + "".join(f"| {m} | " + " | ".join(f"{v[c]:.1f}" for c in cols) + " |\n" for m, v in summary.items())
          + f"\nSuccess (%), severity {a.severity}, {a.episodes} episodes per task, mode and perturbation.\n")
    return write_rollouts(a, out, "perturb", records, summary, md, models)


def table1(a, out):
    """Table 1: success per mode and task."""
    models = find_policies(a.runs, a.modes)
    records = evaluate_success(models, a.tasks, a.episodes, a.seed, videos_dir=os.path.join(out, "videos"),
                               videos_per=a.videos, **rollout_args(a))
    agg = aggregate(records)
    md = table(records, "Success (Table 1)")
    bar_chart(agg, os.path.join(out, "success.png"))
    summary = {m: {"average": per["average"]["pc_success"] / 100,
                   **{t: per[t]["pc_success"] / 100 for t in a.tasks}} for m, per in agg.items()}
    return write_rollouts(a, out, "eval", records, summary, md, models)


def compare_table(a, out):
    """Paired comparison of two result files (or one per training seed on each side)."""
    res = stats.compare(*a.compare, n_boot=a.bootstrap)
    files.write_json(os.path.join(out, "compare.json"), res)
    return {"over_seeds": res["over_seeds"]}


def rollout_args(a):
    """The closed loop's settings from the command line, and main's clock for eval_info.json."""
    return {"exec_steps": a.exec_steps, "num_envs": a.num_envs, "workers": a.workers, "timing": a.timing}


def write_rollouts(a, out, name, records, summary, md, models):
    """Print a rollout table; write <name>_info.json (every episode, and where it came
    from: split, benchmark, checkpoints, batch, wall time) and its markdown."""
    print(md)
    info = {"per_episode": records, "aggregated": aggregate(records) if records else {}, "summary": summary,
            "split": a.split, "benchmark_version": xarm_env.BENCHMARK_VERSION, "episodes": a.episodes, "seed": a.seed,
            "exec_steps": a.exec_steps, "num_envs": a.num_envs, "workers": a.workers,
            "checkpoints": {m: model.source for m, model in models.items()},
            "wall_s": round(time.time() - a.start, 1), "timing": {k: round(v, 2) for k, v in a.timing.items()},
            "torch": torch.__version__, "command": " ".join(sys.argv)}
    files.write_json(os.path.join(out, f"{name}_info.json"), info)
    files.write_text(os.path.join(out, "results.md" if name == "eval" else f"{name}_results.md"), md + "\n")
    return summary


# The flag that selects each table (checked in this order); none of them: Table 1.
COMMANDS = (("compare", compare_table), ("latency", table5),
            ("imagine", figure4), ("latent_intervention", table3), ("perturb", table2))


def main(argv=None):
    p = argparse.ArgumentParser(description="Evaluate fast / joint / lawa policies.")
    p.add_argument("--modes", default=",".join(wam.MODES), help="comma-separated modes")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="episodes per mode and task")
    p.add_argument("--runs", default="runs", help="directory holding runs/<mode>/ckpt.pt")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--split", default="val", choices=list(xarm_env.SPLIT_SEEDS),
                   help="episode seeds: val (from 1,000,000; every choice is made here) or test (from 3,000,000; "
                   "the final tables only)")
    p.add_argument("--seed", type=int, default=None, help="first episode seed (default: the split's first)")
    p.add_argument("--num-envs", type=int, default=NUM_ENVS, help="episodes run side by side, one batched policy "
                   "call per chunk (outcomes do not depend on it)")
    p.add_argument("--workers", type=int, default=WORKERS, help="step the environments in this many worker processes "
                   "(0: in this process)")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), default=None,
                   help="paired comparison of two result files: FILE[,FILE...][@key=value[+key=value]], one file per "
                   "training seed, e.g. runs/eval/eval_info.json@mode=lawa runs/eval/eval_info.json@mode=fast")
    p.add_argument("--bootstrap", type=int, default=10_000, help="with --compare: bootstrap resamples")
    p.add_argument("--latency", action="store_true", help="Table 5: per-chunk latency of the three modes")
    p.add_argument("--latency-chunks", type=int, default=30, help="timed chunks per mode")
    p.add_argument("--latency-batch", type=int, default=NUM_ENVS,
                   help="with --latency: a second row at this batch size (default: the evaluation's)")
    p.add_argument("--compile", action="store_true", help="with --latency: also time torch.compile'd denoising steps")
    p.add_argument("--device", default="cpu", help="torch device for --latency (cpu, cuda)")
    p.add_argument("--perturb", default="", help="Table 2: comma-separated perturbations or 'all'")
    p.add_argument("--severity", type=float, default=1.0, help="perturbation severity in [0, 1]")
    p.add_argument("--latent-intervention", default="", help="Table 3: comma-separated rows beside the unperturbed "
                   f"one, or 'all': {', '.join(INTERVENTIONS)} (perturb LAWA's model-visible latent state, or give it "
                   "the expert's true future latents)")
    p.add_argument("--sigma", type=float, default=1.0, help="std of the Gaussian latent intervention")
    p.add_argument("--imagine", action="store_true", help="Figure 4: attention maps; LAWA's imagined intentions decoded")
    p.add_argument("--videos", type=int, default=1, help="rollout videos per mode and task")
    p.add_argument("--exec-steps", type=int, default=EXEC_STEPS, help="actions executed per predicted chunk")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    a.start, a.timing = time.time(), {}  # wall clock and its split, for eval_info.json
    a.modes = [m for m in a.modes.split(",") if m]
    try:
        a.tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    a.perturb = list(xarm_env.PERTURBATIONS) if a.perturb == "all" else [x for x in a.perturb.split(",") if x]
    a.latent_intervention = (list(INTERVENTIONS) if a.latent_intervention == "all"
                             else [x for x in a.latent_intervention.split(",") if x])
    for kind, given, known, also in (("mode", a.modes, wam.MODES, ""),
                                     ("perturbation", a.perturb, xarm_env.PERTURBATIONS, " or all"),
                                     ("latent intervention", a.latent_intervention, INTERVENTIONS, " or all")):
        for x in given:
            if x not in known:
                p.error(f"unknown {kind} {x!r}; choose from {', '.join(known)}{also}")
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if a.num_envs < 1:
        p.error(f"--num-envs must be >= 1, got {a.num_envs}")
    if a.workers < 0:
        p.error(f"--workers must be >= 0, got {a.workers}")
    if a.latency_chunks < 1 or a.latency_batch < 1:
        p.error(f"--latency-chunks and --latency-batch must be >= 1, got {a.latency_chunks} and {a.latency_batch}")
    if a.sigma < 0:
        p.error(f"--sigma must be >= 0, got {a.sigma}")
    if not 0 <= a.severity <= 1:
        p.error(f"--severity must be in [0, 1], got {a.severity}")
    if a.videos < 0 or a.bootstrap < 1:
        p.error(f"--videos must be >= 0 and --bootstrap >= 1, got {a.videos} and {a.bootstrap}")
    if not 1 <= a.exec_steps <= wam.WAMConfig.horizon:
        p.error(f"--exec-steps must be in [1, {wam.WAMConfig.horizon}], got {a.exec_steps}")
    first = xarm_env.SPLIT_SEEDS[a.split]
    a.seed = first if a.seed is None else a.seed
    others = sorted(v for v in xarm_env.SPLIT_SEEDS.values() if v > first)
    if not (first <= a.seed and a.seed + a.episodes <= (others[0] if others else float("inf"))):
        p.error(f"--seed {a.seed} with {a.episodes} episodes leaves the {a.split} range (from {first})")
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    command = next((fn for flag, fn in COMMANDS if getattr(a, flag)), table1)
    try:
        res = command(a, out)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
