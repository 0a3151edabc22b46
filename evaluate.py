"""Evaluation: the paper's experiments at CPU scale (Experiments; Tables 1, 2, 5, 6
and Figure 7), side by side for fast / joint / lawa.

  python evaluate.py                               # Table 1: success per task, 95% intervals,
                                                   #   and where each first grasp went
  python evaluate.py --latency                     # Table 6: per-chunk latency, interleaved
  python evaluate.py --perturb all                 # Table 2: zero-shot robustness
  python evaluate.py --latent-intervention gaussian   # Table 5 (or: shuffle)
  python evaluate.py --imagine                     # imagined intentions + Figure 7 attention
  python evaluate.py --tokenizer                   # held-out tokenizer metrics
  python evaluate.py --heading                     # does the first chunk head where the expert does?
  python evaluate.py --study                       # everything above, trained and run: results/

Outputs go to runs/eval/ (eval_info.json, results.md, success.png, videos/).
"""
import argparse
import dataclasses
import json
import math
import os
import sys
import time
import warnings

import numpy as np
import torch

import train
import wam
import xarm_env

DEFAULT_EPISODES = 20  # per mode and task: 3 modes x 4 tasks x 20 fits in 10 minutes on 2 cores
EXEC_STEPS = 4         # actions executed per predicted chunk of 8 (receding horizon)


# ----------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------
def wilson_interval(successes, n, z=1.96):
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


# ----------------------------------------------------------------------------
# Rollouts
# ----------------------------------------------------------------------------
def rollout(model, task, seed, perturbation="none", severity=1.0, latent_hook=None, record=False,
            exec_steps=EXEC_STEPS):
    """One closed-loop episode. The policy's noise is seeded by the episode seed,
    so the same checkpoint and seeds give identical results."""
    env = xarm_env.make_env(task, perturbation=perturbation, severity=severity)
    obs, info = env.reset(seed=seed)
    g = torch.Generator().manual_seed(seed)
    hook = latent_hook(g) if latent_hook is not None else None
    queue, frames, success, unstable = [], [], False, False
    start = env.grasp_target()
    close_xy, moved, grip = None, 0.0, -1.0  # grasp diagnostics (see below); the env resets the gripper open
    for t in range(env.max_steps):
        if not queue:
            chunk = model.predict_action_chunk(obs, obs["instruction"], generator=g, latent_hook=hook)[0]
            queue = list(chunk[:exec_steps])
        if record:
            frames.append(np.concatenate([obs["base"], obs["wrist"]], 1))
        action = queue.pop(0)
        if close_xy is None and action[4] > 0 >= grip:  # the first closing of the gripper
            close_xy = float(np.linalg.norm(obs["state"][:2] - env.grasp_target()[:2]))  # state[:3]: tool centre
        grip = action[4]
        obs, _, terminated, truncated, info = env.step(action)
        # How far the grasp target has been carried: lifted (objects) or pulled (the handle).
        moved = max(moved, float(abs(env.grasp_target() - start)[0 if task == "drawer" else 2]))
        if info.get("unstable"):
            warnings.warn(f"{task} seed {seed}: physics went unstable; counted as a failure")
            unstable = True
            break
        if info["is_success"]:
            success = True
            break
        if truncated:
            break
    if record:
        frames.append(np.concatenate([obs["base"], obs["wrist"]], 1))
    env.close()
    # close_xy_mm: horizontal distance from the tool centre to the grasp target when the
    # gripper first closes (None: it never closed); moved_mm: how far the target rose
    # (the handle: how far it was pulled). They say where a failure happened.
    return {"success": success, "steps": t + 1, "unstable": unstable, "frames": frames if record else None,
            "close_xy_mm": None if close_xy is None else round(1000 * close_xy, 1), "moved_mm": round(1000 * moved, 1)}


def heading_agreement(models, task, seeds):
    """Where does the first chunk go? From the same reset: the cosine between the
    horizontal (xy) end-effector displacement of a policy's first chunk (the sum of
    its H actions) and that of the expert's first H actions. The vertical part is left
    out: it is the same in every episode. Returns ({mode: cosine}, blind). `blind`
    scores the expert's mean displacement over these seeds: one heading for every
    scene, about the best a policy that ignores its images can do. No rollouts, so it
    is a cheap test of whether a policy localises its first target from pixels."""
    env = xarm_env.make_env(task)
    H = next(iter(models.values())).cfg.horizon
    cos = lambda u, v: float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v) + 1e-9))
    d_expert, scores = [], {m: [] for m in models}
    for s in seeds:
        env.reset(seed=s)
        expert, d = xarm_env.Expert(env), np.zeros(2)
        for _ in range(H):
            a = expert.act()
            d += a[:2]
            env.step(a)
        d_expert.append(d)
        obs, _ = env.reset(seed=s)
        for m, model in models.items():
            chunk = model.predict_action_chunk(obs, obs["instruction"], generator=torch.Generator().manual_seed(s))[0]
            scores[m].append(cos(chunk[:, :2].sum(0), d))
    env.close()
    mean = np.mean(d_expert, 0)
    return {m: float(np.mean(v)) for m, v in scores.items()}, float(np.mean([cos(mean, e) for e in d_expert]))


def write_video(path, frames, fps=10, scale=4):
    """mp4 (mp4v) that OpenCV reads back, written atomically."""
    import cv2
    h, w = frames[0].shape[:2]
    with xarm_env.atomic_path(path) as tmp:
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
    with xarm_env.atomic_path(path) as tmp:
        cv2.imwrite(tmp, strip[..., ::-1])


def find_policies(runs, modes):
    found = {}
    for m in modes:
        path = os.path.join(runs, m, "ckpt.pt")
        if os.path.exists(path):
            model, state = train.load_policy(path)
            if not state.get("done"):
                print(f"warning: {path} is from an unfinished run; evaluating it anyway", file=sys.stderr)
            if model.cfg.mode != m:
                raise ValueError(f"checkpoint {path} is a {model.cfg.mode!r} model, expected {m!r}")
            found[m] = model
    if not found:
        raise FileNotFoundError(f"no trained policy under {runs}/{{{','.join(modes)}}}/ckpt.pt; "
                                f"train one with: python train.py --mode lawa")
    return found


def evaluate_success(models, tasks, episodes, seed0, perturbation="none", severity=1.0, latent_hook=None,
                     videos_dir=None, videos_per=1, desc="eval", exec_steps=EXEC_STEPS):
    """Every (mode, task, episode). Returns per-episode records."""
    from tqdm import tqdm
    records = []
    total = len(models) * len(tasks) * episodes
    bar = tqdm(total=total, desc=desc, dynamic_ncols=True)
    wins = 0
    for mode, model in models.items():
        hook = latent_hook if mode == "lawa" else None
        for task in tasks:
            for i in range(episodes):
                seed = seed0 + i
                rec = videos_dir is not None and i < videos_per
                r = rollout(model, task, seed, perturbation, severity, hook, record=rec, exec_steps=exec_steps)
                if rec:
                    os.makedirs(videos_dir, exist_ok=True)
                    tag = "" if perturbation == "none" else f"_{perturbation}"
                    name = os.path.join(videos_dir, f"{mode}_{task}{tag}_seed{seed}")
                    write_video(name + ".mp4", r["frames"])
                    write_stills(name + ".png", r["frames"])
                records.append({"mode": mode, "task": task, "seed": seed, "success": bool(r["success"]),
                                "steps": r["steps"], "unstable": r["unstable"], "perturbation": perturbation,
                                "close_xy_mm": r["close_xy_mm"], "moved_mm": r["moved_mm"]})
                wins += r["success"]
                bar.update(1)
                bar.set_postfix(success=f"{wins / len(records):.2f}")
    bar.close()
    return records


def aggregate(records):
    """{mode: {task: {success, n, ci}, average: {...}}} in the manner of LeRobot's eval_info."""
    out = {}
    for mode in dict.fromkeys(r["mode"] for r in records):
        rs = [r for r in records if r["mode"] == mode]
        per = {}
        for task in dict.fromkeys(r["task"] for r in rs):
            s = [r["success"] for r in rs if r["task"] == task]
            per[task] = {"pc_success": 100 * float(np.mean(s)), "n": len(s), "ci95": [100 * x for x in wilson_interval(sum(s), len(s))]}
        s = [r["success"] for r in rs]
        per["average"] = {"pc_success": 100 * float(np.mean(s)), "n": len(s), "ci95": [100 * x for x in wilson_interval(sum(s), len(s))]}
        out[mode] = per
    return out


def table(agg, title):
    tasks = [t for t in next(iter(agg.values())) if t != "average"]
    lines = [f"### {title}", "", "| mode | " + " | ".join(tasks) + " | average (95% CI) |",
             "|---|" + "---|" * (len(tasks) + 1)]
    for mode, per in agg.items():
        a = per["average"]
        lines.append(f"| {mode} | " + " | ".join(f"{per[t]['pc_success']:.1f}" for t in tasks)
                     + f" | {a['pc_success']:.1f} [{a['ci95'][0]:.1f}, {a['ci95'][1]:.1f}] |")
    n = next(iter(agg.values()))[tasks[0]]["n"]
    lines.append(f"\nSuccess rate (%), {n} episodes per task and mode on held-out seeds.\n")
    return "\n".join(lines)


def grasp_table(records, carried_mm=20.0):
    """Where the first grasp went, per mode and task: the median horizontal miss (mm)
    when the gripper first closed, and the share of episodes whose target was carried
    at least `carried_mm` (lifted; the handle pulled)."""
    tasks = list(dict.fromkeys(r["task"] for r in records))
    lines = ["### Where the first grasp went", "", "| mode | " + " | ".join(tasks) + " |",
             "|---|" + "---|" * len(tasks)]
    for mode in dict.fromkeys(r["mode"] for r in records):
        cells = []
        for task in tasks:
            rs = [r for r in records if r["mode"] == mode and r["task"] == task]
            miss = [r["close_xy_mm"] for r in rs if r["close_xy_mm"] is not None]
            carried = np.mean([r["moved_mm"] >= carried_mm for r in rs])
            cells.append(f"{np.median(miss):.0f} mm, {100 * carried:.0f}%" if miss else f"never closed, {100 * carried:.0f}%")
        lines.append(f"| {mode} | " + " | ".join(cells) + " |")
    lines.append(f"\nMedian distance (tool centre to target, horizontal) when the gripper first closed; share of "
                 f"episodes whose target rose (the drawer handle: was pulled) at least {carried_mm:.0f} mm.\n")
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
    train.save_figure(fig, path)


# ----------------------------------------------------------------------------
# Latency (Table 6)
# ----------------------------------------------------------------------------
def measure_latency(fns, n=30, warmup=5):
    """Median wall time (ms) of each callable, calls interleaved round-robin after warm-up."""
    times = {k: [] for k in fns}
    for i in range(warmup + n):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            dt = time.perf_counter() - t0
            if i >= warmup:
                times[k].append(dt)
    return {k: 1000 * float(np.median(v)) for k, v in times.items()}


def latent_hooks(cfg, sigma=1.0):
    """Table 5's inputs: {name: (generator -> hook on the model-visible latent) or None}."""
    return {"unperturbed": None, "gaussian": lambda g: wam.gaussian_latent_hook(sigma, g),
            "shuffle": lambda g: wam.shuffle_latent_hook(cfg, g)}


def chunk_flops(fn):
    """Floating-point operations of one call (matmuls, convolutions and attention, as
    torch's FlopCounterMode counts them): hardware-independent, unlike milliseconds."""
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def latency(runs, n=30):
    """End to end (observation in, action chunk out) at the default config; random
    weights where no checkpoint exists: latency does not depend on the weights."""
    env = xarm_env.make_env("pick_place")
    obs, _ = env.reset(seed=xarm_env.EVAL_SEED_OFFSET)
    env.close()
    vocab = train.instruction_vocabulary()
    fns, source = {}, {}
    for mode in wam.MODES:
        path = os.path.join(runs, mode, "ckpt.pt")
        if os.path.exists(path):
            model, _ = train.load_policy(path)
            source[mode] = path
        else:
            _, wcfg = train.model_configs(train.TrainConfig(mode=mode), vocab)
            torch.manual_seed(0)
            model = wam.WorldActionModel(wcfg).eval()
            source[mode] = "random init"
        fns[mode] = (lambda m: (lambda: m.predict_action_chunk(obs, obs["instruction"])))(model)
    res = {f"{m}_ms": v for m, v in measure_latency(fns, n=n).items()}
    res.update({f"{m}_gflop": chunk_flops(fn) / 1e9 for m, fn in fns.items()})
    return res, source


# ----------------------------------------------------------------------------
# Looking inside: imagined intentions and action-to-vision attention (Figure 7)
# ----------------------------------------------------------------------------
@torch.no_grad()
def imagine(models, runs, out_dir, tasks, seed):
    """LAWA's predicted latents, decoded by the tokenizer's forward and mask decoders
    from o_t onwards (each imagined frame feeds the next), beside the real frames the
    policy then saw. Also the action tokens' last-layer attention over the base-camera
    tokens for fast and lawa."""
    import cv2
    os.makedirs(out_dir, exist_ok=True)
    written = []
    lawa = models.get("lawa")
    if lawa is not None:
        state = train.load_checkpoint(os.path.join(runs, "lawa", "ckpt.pt"))
        tokenizer = train.load_tokenizer(state["tokenizer"])
        for task in tasks:
            env = xarm_env.make_env(task)
            obs, _ = env.reset(seed=seed)
            g = torch.Generator().manual_seed(seed)
            frames = []
            for _ in range(env.max_steps // lawa.cfg.horizon):
                actions, out = lawa.predict_action_chunk(obs, obs["instruction"], return_all=True, generator=g)
                prev = torch.as_tensor(obs["base"]).permute(2, 0, 1)[None].float() / 255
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
    # Attention maps: action queries -> base-camera tokens (the first 16 obs tokens).
    tiles = []
    for mode in ("fast", "lawa"):
        if mode not in models:
            continue
        model = models[mode]
        row = []
        for task in tasks:
            env = xarm_env.make_env(task)
            obs, _ = env.reset(seed=seed)
            g = torch.Generator().manual_seed(seed)  # seeded, so the map is the same on every run
            for _ in range(10):  # a few steps in, once the arm is moving
                obs, *_ = env.step(model.predict_action_chunk(obs, obs["instruction"], generator=g)[0][0])
            env.close()
            _, out = model.predict_action_chunk(obs, obs["instruction"], return_all=True, need_weights=True,
                                                generator=g)
            w = out["attention"][0]                                   # (h, S_q, S_obs + S_q)
            n_act, n_tok = model.cfg.horizon, model.cfg.frame_tokens
            att = w[:, -n_act:, :n_tok].mean((0, 1))                  # action rows, base-camera columns
            g = int(math.isqrt(n_tok))
            heat = cv2.resize((att / att.max()).view(g, g).numpy(), (64, 64), interpolation=cv2.INTER_CUBIC)
            color = cv2.applyColorMap((np.clip(heat, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
            row.append((0.55 * obs["base"] + 0.45 * color).astype(np.uint8))
        tiles.append(np.concatenate(row, 1))
    if tiles:
        img = np.concatenate(tiles, 0)
        img = cv2.resize(img, (img.shape[1] * 3, img.shape[0] * 3), interpolation=cv2.INTER_NEAREST)
        path = os.path.join(out_dir, "attention.png")
        with xarm_env.atomic_path(path) as tmp:
            cv2.imwrite(tmp, img[..., ::-1])
        written.append(path)
    return written


# ----------------------------------------------------------------------------
# Tokenizer metrics
# ----------------------------------------------------------------------------
def tokenizer_metrics(path, data="data", batches=8):
    import tokenizer as tok
    model = train.load_tokenizer(path)
    state = train.load_checkpoint(path)
    trained = json.loads(state.get("sources", "{}"))
    sources = train.load_sources(os.path.join(data, "robot"), os.path.join(data, "ego"), split="val",
                               use_ego="ego" in trained)
    for s in sources:  # the strides and weights the tokenizer was trained with
        if s.name in trained:
            s.stride, s.weight = trained[s.name]["stride"], trained[s.name]["weight"]
        else:
            s.weight = 1.0 / len(sources)
    sampler = tok.ClipSampler(sources, model.cfg.clip_frames, seed=123)
    torch.manual_seed(0)
    res = tok.evaluate_tokenizer(model, sampler, batches=batches)
    res["sources"] = {}
    for s in sources:  # the same metrics per source: the policy only ever sees robot clips
        torch.manual_seed(0)
        one = tok.ClipSampler([dataclasses.replace(s, weight=1.0)], model.cfg.clip_frames, seed=123)
        res["sources"][s.name] = tok.evaluate_tokenizer(model, one, batches=batches)
    return res


# ----------------------------------------------------------------------------
# The study: the paper's comparisons at CPU scale, one resumable command
# ----------------------------------------------------------------------------
# Step and episode budgets per study preset. "default" is sized for 3 hours on 2 cores
# (README, "The study"); "tiny" is for the tests.
STUDY_BUDGETS = {
    "default": dict(preset="default", seeds=(0, 1, 2), tasks=xarm_env.TASKS, tokenizer_steps=500,
                    video_steps=300, policy_steps=700, episodes=6, heading_episodes=20, perturb_episodes=2,
                    latency_chunks=30),
    "tiny": dict(preset="tiny", seeds=(0,), tasks=("drawer",), tokenizer_steps=0, video_steps=0,
                 policy_steps=0, episodes=1, heading_episodes=1, perturb_episodes=1, latency_chunks=3),
}
FEW_SHOT = 0.1
# The paper's numbers (RoboCasa, Tables 3, 6, 7 and Figure 6), printed beside ours.
PAPER = {"table1": {("fast", FEW_SHOT): 56.0, ("fast", 1.0): 76.3, ("joint", FEW_SHOT): 64.1,
                    ("joint", 1.0): 78.8, ("lawa", FEW_SHOT): 65.6, ("lawa", 1.0): 80.8},
         "table3_noego": {("fast", FEW_SHOT): 54.5, ("fast", 1.0): 74.6, ("joint", FEW_SHOT): 63.1,
                          ("joint", 1.0): 78.3, ("lawa", FEW_SHOT): 59.7, ("lawa", 1.0): 76.3},
         "table7": {"none": (54.5, 74.6), "+LA": (59.7, 76.3), "+LA+EP": (64.8, 79.3),
                    "+LA+EP+Flow": (63.5, 78.6), "+LA+EP+Mask": (65.6, 80.8)},
         "latency_ms": {"fast": 196.5, "joint": 593.1, "lawa": 338.5}}


def study_plan(seeds):
    """Every policy the study trains (deduplicated, by name) and which table cell each
    fills. The variants' defaults are Table 1 cells, so they are trained once."""
    cells = {}

    def cell(mode, seed=0, fraction=1.0, no_ego=False, ego_fraction=1.0, aux="mask", aux_grad=0.0):
        name = (f"{mode}_data{fraction:g}_seed{seed}" + ("_noego" if no_ego else "")
                + (f"_ego{ego_fraction:g}" if ego_fraction < 1 else "") + ("" if aux == "mask" else f"_aux{aux}")
                + (f"_grad{aux_grad:g}" if aux_grad else ""))
        cells[name] = dict(mode=mode, seed=seed, data_fraction=fraction, no_ego=no_ego,
                           ego_fraction=ego_fraction, aux=aux, aux_grad=aux_grad)
        return name

    settings = (FEW_SHOT, 1.0)
    tables = {
        "table1": {(m, f): [cell(m, s, f) for s in seeds] for f in settings for m in wam.MODES},
        "table3": {(m, f, ego): cell(m, fraction=f, no_ego=not ego) for f in settings for m in wam.MODES
                   for ego in (False, True)},
        "figure6": {(m, e): cell(m, ego_fraction=e) for m in ("fast", "lawa") for e in (0.1, 0.5, 1.0)},
        # Table 7's auxiliary losses shape the latent, as in the paper (aux_grad = 1).
        "table7": {(row, f): cell(m, fraction=f, **kw) for f in settings for row, m, kw in (
            ("none", "fast", dict(no_ego=True)), ("+LA", "lawa", dict(no_ego=True, aux="none")),
            ("+LA+EP", "lawa", dict(aux="none")), ("+LA+EP+Flow", "lawa", dict(aux="flow", aux_grad=1.0)),
            ("+LA+EP+Mask", "lawa", dict(aux="mask", aux_grad=1.0)))},
    }
    return cells, tables


def _pretraining_jobs(cells):
    """The tokenizers and video experts the cells need, each trained once."""
    jobs = {}
    for c in cells.values():
        ego = dict(no_ego=c["no_ego"], ego_fraction=c["ego_fraction"])
        v = train.TrainConfig(stage="video", **ego)
        jobs[train.video_name(v)] = dict(stage="video", **ego)
        if c["mode"] == "lawa":
            aux = dict(aux=c["aux"], aux_grad=c["aux_grad"])
            jobs[train.tokenizer_name(train.TrainConfig(stage="tokenizer", **aux, **ego))] = dict(
                stage="tokenizer", **aux, **ego)
    return jobs


def _flags(d):
    """train.py flags for a dict of TrainConfig fields (a bool at its default gives no flag)."""
    defaults = {f.name: f.default for f in dataclasses.fields(train.TrainConfig)}
    out = []
    for k, v in d.items():
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            out += [] if v == defaults[k] else [flag] if v else [f"--no-{flag[2:]}"]
        else:
            out += [flag, str(v)]
    return out


def study(out, budget_name="default", data="data"):
    """Train and evaluate every cell, then latency, interventions and perturbations;
    write <out>/study.json, study.md and plots. Finished work is skipped on a rerun."""
    b = STUDY_BUDGETS[budget_name]
    cells, tables = study_plan(b["seeds"])
    runs, cell_dir = os.path.join(out, "runs"), os.path.join(out, "cells")
    os.makedirs(cell_dir, exist_ok=True)
    common = {"preset": b["preset"], "runs": runs, "data": data}
    # (name, estimated seconds, function) for every job; estimates only drive the ETA.
    jobs = []
    for name, j in _pretraining_jobs(cells).items():
        # measured steps/s (fresh clone, commit c0be3c5): tokenizer 3.6, video 7.2
        steps = b[j["stage"] + "_steps"]
        jobs.append((f"pretrain {name}", steps / 3.6 if j["stage"] == "tokenizer" else steps / 7.2,
                     lambda name=name, j=j, steps=steps: _pretrain(name, {**common, **j, "steps": steps})))
    for name, c in cells.items():
        # measured (commit c0be3c5; fast: its rate once running alone): policy steps/s per mode, loading (latent targets for
        # lawa), about 1.1 s per evaluated episode, 0.2 s per heading seed
        est = b["policy_steps"] / {"fast": 4.8, "joint": 5.1, "lawa": 4.1}[c["mode"]]
        est += (25 if c["mode"] == "lawa" else 10) + len(b["tasks"]) * (1.1 * b["episodes"] + 0.2 * b["heading_episodes"])
        jobs.append((f"cell {name}", est, lambda name=name, c=c: _study_cell(name, c, b, common, cell_dir)))
    # Latency does not depend on the weights: random-init models at the default config
    # (no <runs>/<mode>/ckpt.pt exists under the study's runs, which are named by cell).
    jobs.append(("latency", 20, lambda: _study_extra(out, "latency", lambda: latency(runs, b["latency_chunks"])[0])))
    full = {m: tables["table1"][(m, 1.0)][0] for m in wam.MODES}
    for kind in ("gaussian", "shuffle"):
        jobs.append((f"latent {kind}", 2.6 * len(b["tasks"]) * b["episodes"] * len(b["seeds"]),  # 2.6 s per episode
                     lambda kind=kind: _study_extra(out, f"intervention_{kind}", lambda: _study_intervention(
                         tables["table1"][("lawa", 1.0)], kind, b, out))))
    # 2.3 s per perturbed episode (the three modes' average)
    jobs.append(("perturbations", 2.3 * 3 * len(xarm_env.PERTURBATIONS) * len(b["tasks"]) * b["perturb_episodes"],
                 lambda: _study_extra(out, "perturb", lambda: _study_perturb(full, b, runs))))
    remaining = sum(e for _, e, _ in jobs)
    # Seconds spent per job, summed over every run of the command (a resumed job adds
    # its new time), so the study's total cost is known however often it was interrupted.
    timing_path = os.path.join(out, "timing.json")
    timing = json.load(open(timing_path)) if os.path.exists(timing_path) else {}
    ran_est, ran_s, t0 = 0.0, 0.0, time.time()
    print(f"study ({budget_name}): {len(cells)} policies, {len(jobs)} jobs, estimated "
          f"{remaining / 3600:.1f} h on 2 cores; results in {out}/", file=sys.stderr)
    for i, (name, est, fn) in enumerate(jobs):
        t = time.time()
        try:
            interrupted = fn() == "interrupted"
        except KeyboardInterrupt:  # during an evaluation: that job's results are not written
            interrupted = True
        dt, remaining = time.time() - t, remaining - est
        if dt > 1:  # jobs found finished on a rerun take no time and say nothing about speed
            timing[name] = round(timing.get(name, 0.0) + dt, 1)
            train.write_json(timing_path, timing)
            ran_est, ran_s = ran_est + est, ran_s + dt
        if interrupted:
            print(f"study interrupted at {name}; rerun the same command to resume", file=sys.stderr)
            return 130
        eta = remaining * (ran_s / ran_est if ran_est else 1.0)
        print(f"[study {i + 1}/{len(jobs)}] {name}: {dt:.0f} s; elapsed {(time.time() - t0) / 60:.1f} min, "
              f"ETA {eta / 60:.1f} min", file=sys.stderr)
    results = study_results(out, cells, tables, b)
    return 0 if results else 1


def _pretrain(name, flags):
    path = os.path.join(flags["runs"], name, "ckpt.pt")
    if not (os.path.exists(path) and train.load_checkpoint(path).get("done")):
        return _train(flags)


def _train(flags):
    rc = train.main(_flags(flags))
    if rc == 130:
        return "interrupted"
    if rc != 0:
        raise RuntimeError(f"train.py {' '.join(_flags(flags))} failed (exit {rc})")


def _study_cell(name, c, b, common, cell_dir):
    path = os.path.join(cell_dir, name + ".json")
    if os.path.exists(path):
        return None
    run = os.path.join(common["runs"], name)
    if _train({**common, **c, "stage": "policy", "steps": b["policy_steps"], "out": run}) == "interrupted":
        return "interrupted"
    model, _ = train.load_policy(os.path.join(run, "ckpt.pt"))
    recs = evaluate_success({c["mode"]: model}, b["tasks"], b["episodes"], xarm_env.EVAL_SEED_OFFSET, desc=name)
    # The held-out heading: a continuous measure of whether the policy finds its first
    # target, informative where success is 0 (README, "Do the policies find their target").
    heading, blind = {}, {}
    seeds = range(xarm_env.EVAL_SEED_OFFSET, xarm_env.EVAL_SEED_OFFSET + b["heading_episodes"])
    for task in b["tasks"]:
        pol, blind[task] = heading_agreement({c["mode"]: model}, task, seeds)
        heading[task] = pol[c["mode"]]
    train.write_json(path, {"cell": c, "records": recs, "success": aggregate(recs)[c["mode"]],
                            "heading": heading, "heading_blind": blind})


def _study_extra(out, name, fn):
    path = os.path.join(out, "cells", name + ".json")
    if not os.path.exists(path):
        train.write_json(path, fn())


def _study_intervention(names, kind, b, out):
    """Table 5 on the full-data LAWA seeds. The unperturbed success is the cell's own
    (the same policy, seeds and policy noise), so only the intervention is rolled out."""
    res = {"unperturbed": [], kind: []}
    for name in names:
        cell = json.load(open(os.path.join(out, "cells", name + ".json")))
        res["unperturbed"].append(cell["success"]["average"]["pc_success"])
        model, _ = train.load_policy(os.path.join(out, "runs", name, "ckpt.pt"))
        recs = evaluate_success({"lawa": model}, b["tasks"], b["episodes"], xarm_env.EVAL_SEED_OFFSET,
                                latent_hook=latent_hooks(model.cfg)[kind], desc=f"{name} {kind}")
        res[kind].append(100 * float(np.mean([r["success"] for r in recs])))
    return res


def _study_perturb(full, b, runs):
    models = {m: train.load_policy(os.path.join(runs, name, "ckpt.pt"))[0] for m, name in full.items()}
    res = {}
    for x in xarm_env.PERTURBATIONS:
        recs = evaluate_success(models, b["tasks"], b["perturb_episodes"], xarm_env.EVAL_SEED_OFFSET, x,
                                desc=f"perturb {x}")
        for m, per in aggregate(recs).items():
            res.setdefault(m, {})[x] = per["average"]["pc_success"]
    return res


def _mean_std(values):
    return (float(np.mean(values)), float(np.std(values)) if len(values) > 1 else 0.0)


def study_results(out, cells, tables, b):
    """Tables (mean ± std over seeds, the paper beside), plots and study.json."""
    sr, per_task, heading, blind = {}, {}, {}, {}
    for name in cells:
        path = os.path.join(out, "cells", name + ".json")
        if os.path.exists(path):
            cell = json.load(open(path))
            sr[name] = cell["success"]["average"]["pc_success"]
            per_task[name] = {t: cell["success"][t]["pc_success"] for t in b["tasks"]}
            heading[name], blind = cell["heading"], cell["heading_blind"]  # blind: the same seeds in every cell
    extra = {}
    for name in ("latency", "intervention_gaussian", "intervention_shuffle", "perturb"):
        path = os.path.join(out, "cells", name + ".json")
        extra[name] = json.load(open(path)) if os.path.exists(path) else None
    fmt = lambda v: f"{v[0]:.1f} ± {v[1]:.1f}" if isinstance(v, tuple) else ("—" if v is None else f"{v:.1f}")
    get = sr.get
    # A cell's held-out heading averaged over the tasks (None before the cell has run).
    hmean = lambda name: float(np.mean(list(heading[name].values()))) if name in heading else None
    hfmt = lambda v: "—" if v is None else f"{v:.2f}"
    blind_note = f" (`blind`: {np.mean(list(blind.values())):.2f})" if blind else ""
    n_ep = len(b["tasks"]) * b["episodes"]
    md = [f"# LAWA at CPU scale: the study\n\nBudget `{json.dumps(b)}`. "
          f"Success (%) over {len(b['tasks'])} tasks x {b['episodes']} held-out episodes = {n_ep} episodes "
          f"per policy; RoboCasa numbers from the paper beside them.\n"]
    t1 = {}
    md.append("## Table 1: paradigms, few-shot (10% of demos) and full\n\n| mode | few-shot | paper | full | paper |"
              "\n|---|---|---|---|---|")
    for m in wam.MODES:
        row = []
        for f in (FEW_SHOT, 1.0):
            vals = [sr[n] for n in tables["table1"][(m, f)] if n in sr]
            t1[(m, f)] = _mean_std(vals) if vals else None
            row += [fmt(t1[(m, f)]), fmt(PAPER["table1"][(m, f)])]
        md.append(f"| {m} | " + " | ".join(row) + " |")
    md.append(f"\nmean ± std over seeds {list(b['seeds'])}.\n")
    tasks = list(b["tasks"])
    md.append("### Table 1 per task: success (%) and held-out heading\n\nThe heading is the cosine between the "
              "first chunk's horizontal direction and the expert's, on "
              f"{b['heading_episodes']} held-out seeds per task (`--heading`); `blind` is one heading for every "
              "scene.\n\n| mode | demos | " + " | ".join(f"{t} SR" for t in tasks) + " | "
              + " | ".join(f"{t} heading" for t in tasks) + " |\n|---|---|" + "---|" * 2 * len(tasks))
    t1_tasks = {}
    for m in wam.MODES:
        for f in (FEW_SHOT, 1.0):
            names = [n for n in tables["table1"][(m, f)] if n in sr]
            if not names:
                continue
            t1_tasks[f"{m}@{f:g}"] = {t: {"success": _mean_std([per_task[n][t] for n in names]),
                                          "heading": _mean_std([heading[n][t] for n in names])} for t in tasks}
            row = t1_tasks[f"{m}@{f:g}"]
            md.append(f"| {m} | {100 * f:g}% | " + " | ".join(fmt(row[t]["success"]) for t in tasks) + " | "
                      + " | ".join(f"{row[t]['heading'][0]:.2f} ± {row[t]['heading'][1]:.2f}" for t in tasks) + " |")
    if blind:
        md.append("| blind | | " + " | ".join("" for _ in tasks) + " | "
                  + " | ".join(f"{blind[t]:.2f}" for t in tasks) + " |")
    md.append("")
    md.append("## Table 3: egocentric pre-training (paper in brackets)\n\n"
              "| mode | few-shot w/o ego | w/ ego | full w/o ego | w/ ego |\n|---|---|---|---|---|")
    for m in wam.MODES:
        paper = lambda f, e: PAPER["table1" if e else "table3_noego"][(m, f)]
        md.append(f"| {m} | " + " | ".join(f"{fmt(get(tables['table3'][(m, f, e)]))} ({paper(f, e)})"
                                         for f in (FEW_SHOT, 1.0) for e in (False, True)) + " |")
    md.append(f"\nHeld-out heading, mean over tasks{blind_note}:\n\n| mode | few-shot w/o ego | w/ ego | full w/o ego | w/ ego |"
              "\n|---|---|---|---|---|")
    for m in wam.MODES:
        md.append(f"| {m} | " + " | ".join(hfmt(hmean(tables['table3'][(m, f, e)]))
                                         for f in (FEW_SHOT, 1.0) for e in (False, True)) + " |")
    md.append("\nseed 0.\n")
    md.append("## Figure 6: fraction of egocentric video (full data)\n\n| mode | 10% | 50% | 100% | "
              "heading 10% | 50% | 100% |\n|---|---|---|---|---|---|---|")
    for m in ("fast", "lawa"):
        md.append(f"| {m} | " + " | ".join(fmt(get(tables['figure6'][(m, e)])) for e in (0.1, 0.5, 1.0)) + " | "
                  + " | ".join(hfmt(hmean(tables['figure6'][(m, e)])) for e in (0.1, 0.5, 1.0)) + " |")
    md.append(f"\nseed 0; heading: held-out, mean over tasks{blind_note}; paper: lawa 77.2 -> 80.8 (full), fast +1.0.\n")
    md.append("## Table 7: components\n\n| LA | EP | AL | few-shot | paper | full | paper | heading few-shot | full |\n"
              "|---|---|---|---|---|---|---|---|---|")
    for row, marks in (("none", ("", "", "")), ("+LA", ("x", "", "")), ("+LA+EP", ("x", "x", "")),
                       ("+LA+EP+Flow", ("x", "x", "Flow")), ("+LA+EP+Mask", ("x", "x", "Mask"))):
        p = PAPER["table7"][row]
        md.append("| " + " | ".join(marks) + f" | {fmt(get(tables['table7'][(row, FEW_SHOT)]))} | {p[0]} | "
                  f"{fmt(get(tables['table7'][(row, 1.0)]))} | {p[1]} | "
                  f"{hfmt(hmean(tables['table7'][(row, FEW_SHOT)]))} | {hfmt(hmean(tables['table7'][(row, 1.0)]))} |")
    md.append(f"\nseed 0; heading: held-out, mean over tasks{blind_note}.\n")
    if extra["latency"]:
        lat = extra["latency"]
        md.append("## Table 6: latency per action chunk (this CPU, batch 1)\n\n| mode | ms | GFLOP | paper (A800, ms) |"
                  "\n|---|---|---|---|")
        for m in wam.MODES:
            md.append(f"| {m} | {lat[m + '_ms']:.1f} | {lat[m + '_gflop']:.3f} | {PAPER['latency_ms'][m]} |")
        md.append(f"\nLAWA/Joint {lat['lawa_ms'] / lat['joint_ms']:.2f} in time, "
                  f"{lat['lawa_gflop'] / lat['joint_gflop']:.2f} in compute (paper 0.57).\n")
    for kind in ("gaussian", "shuffle"):
        r = extra[f"intervention_{kind}"]
        if r:
            md.append(f"## Table 5: latent intervention, {kind}\n\n| input | SR (%) |\n|---|---|\n"
                      f"| unperturbed | {fmt(_mean_std(r['unperturbed']))} |\n| {kind} | {fmt(_mean_std(r[kind]))} |\n")
    if extra["perturb"]:
        px = list(xarm_env.PERTURBATIONS)
        md.append("## Table 2: zero-shot perturbations (full data, seed 0)\n\n| mode | " + " | ".join(px)
                  + " |\n|---|" + "---|" * len(px))
        for m, per in extra["perturb"].items():
            md.append(f"| {m} | " + " | ".join(f"{per[x]:.1f}" for x in px) + " |")
        md.append(f"\n{b['perturb_episodes']} episodes per task, mode and perturbation.\n")
    timing_path = os.path.join(out, "timing.json")
    if os.path.exists(timing_path):
        timing = json.load(open(timing_path))
        md.append(f"Total time of the study's jobs: {sum(timing.values()) / 3600:.2f} h "
                  f"(`timing.json`: seconds per job, summed over every run of the command).\n")
    text = "\n".join(md) + "\n"
    train.write_text(os.path.join(out, "study.md"), text)
    train.write_json(os.path.join(out, "study.json"), {
        "budget": b, "success": sr, "table1": {f"{m}@{f:g}": v for (m, f), v in t1.items()},
        "table1_per_task": t1_tasks, "heading": heading, "heading_blind": blind, **extra})
    _study_plots(out, t1, extra["latency"], {k: get(v) for k, v in tables["figure6"].items()})
    print(text)
    return sr


def _study_plots(out, t1, lat, fig6):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for m in wam.MODES:
        pts = [(f, t1[(m, f)]) for f in (FEW_SHOT, 1.0) if t1.get((m, f))]
        if pts:
            axes[0].errorbar([100 * f for f, _ in pts], [v[0] for _, v in pts], [v[1] for _, v in pts],
                             marker="o", capsize=3, label=m)
    axes[0].set(xlabel="demos used (%)", ylabel="success (%)", title="Table 1", xscale="log")
    for m in ("fast", "lawa"):
        pts = [(e, v) for (mm, e), v in fig6.items() if mm == m and v is not None]
        if pts:
            axes[1].plot([100 * e for e, _ in pts], [v for _, v in pts], marker="o", label=m)
    axes[1].set(xlabel="egocentric video used (%)", ylabel="success (%)", title="Figure 6")
    if lat:
        axes[2].bar(wam.MODES, [lat[m + "_ms"] for m in wam.MODES], color=["C0", "C1", "C2"])
        axes[2].set(ylabel="ms per chunk", title="Table 6 (this CPU)")
    for ax in axes[:2]:
        ax.legend(), ax.grid(alpha=0.3)
    train.save_figure(fig, os.path.join(out, "study.png"))


# ----------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------
def main(argv=None):
    p = argparse.ArgumentParser(description="Evaluate fast / joint / lawa policies.")
    p.add_argument("--modes", default=",".join(wam.MODES), help="comma-separated modes")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="episodes per mode and task")
    p.add_argument("--runs", default="runs", help="directory holding runs/<mode>/ckpt.pt")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--seed", type=int, default=xarm_env.EVAL_SEED_OFFSET, help="first evaluation seed")
    p.add_argument("--latency", action="store_true", help="Table 6: per-chunk latency of the three modes")
    p.add_argument("--latency-chunks", type=int, default=30, help="timed chunks per mode")
    p.add_argument("--perturb", default="", help="Table 2: comma-separated perturbations or 'all'")
    p.add_argument("--severity", type=float, default=1.0, help="perturbation severity in [0, 1]")
    p.add_argument("--latent-intervention", default="", choices=["", "gaussian", "shuffle"],
                   help="Table 5: perturb LAWA's model-visible latent state")
    p.add_argument("--sigma", type=float, default=1.0, help="std of the Gaussian latent intervention")
    p.add_argument("--imagine", action="store_true", help="decode LAWA's imagined intentions; attention maps")
    p.add_argument("--tokenizer", action="store_true", help="held-out tokenizer metrics")
    p.add_argument("--tokenizer-ckpt", default="", help="tokenizer checkpoint (default <runs>/tokenizer/ckpt.pt)")
    p.add_argument("--data", default="data", help="data root (for --tokenizer)")
    p.add_argument("--heading", action="store_true", help="first-chunk heading agreement with the expert, "
                   "on --episodes held-out and as many training seeds")
    p.add_argument("--videos", type=int, default=1, help="rollout videos per mode and task")
    p.add_argument("--exec-steps", type=int, default=EXEC_STEPS, help="actions executed per predicted chunk")
    p.add_argument("--study", action="store_true", help="train and evaluate every comparison of the paper "
                   "(Tables 1, 2, 3, 5, 6, 7, Figure 6) into --out (default results/); resumable")
    p.add_argument("--study-budget", default="default", choices=sorted(STUDY_BUDGETS),
                   help="step and episode budgets of the study (default: 3 hours on 2 cores)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    modes = [m for m in a.modes.split(",") if m]
    tasks = [t for t in a.tasks.split(",") if t]
    for m in modes:
        if m not in wam.MODES:
            p.error(f"unknown mode {m!r}; choose from {', '.join(wam.MODES)}")
    for t in tasks:
        if t not in xarm_env.TASKS:
            p.error(f"unknown task {t!r}; choose from {', '.join(xarm_env.TASKS)}")
    perturbs = list(xarm_env.PERTURBATIONS) if a.perturb == "all" else [x for x in a.perturb.split(",") if x]
    for x in perturbs:
        if x not in xarm_env.PERTURBATIONS:
            p.error(f"unknown perturbation {x!r}; choose from {', '.join(xarm_env.PERTURBATIONS)} or all")
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if not 1 <= a.exec_steps <= wam.WAMConfig.horizon:
        p.error(f"--exec-steps must be in [1, {wam.WAMConfig.horizon}], got {a.exec_steps}")
    out = a.out or ("results" if a.study else os.path.join(a.runs, "eval"))
    torch.set_num_threads(max(1, torch.get_num_threads()))
    try:
        return study(out, a.study_budget, a.data) if a.study else run(a, modes, tasks, perturbs, out)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def run(a, modes, tasks, perturbs, out):
    os.makedirs(out, exist_ok=True)
    if a.tokenizer:
        res = tokenizer_metrics(a.tokenizer_ckpt or os.path.join(a.runs, "tokenizer", "ckpt.pt"), a.data)
        keys = [k for k in res if k != "sources"]
        print("| clips | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys))
        for name, r in [("all (training mix)", res)] + list(res["sources"].items()):
            print(f"| {name} | " + " | ".join(f"{r[k]:.4f}" for k in keys) + " |")
        train.write_json(os.path.join(out, "tokenizer_metrics.json"), res)
        if a.json:
            print(json.dumps(res))
        return 0
    if a.latency:
        res, source = latency(a.runs, a.latency_chunks)
        print("| mode | latency per chunk (ms) | GFLOP per chunk | weights |\n|---|---|---|---|")
        for m in wam.MODES:
            print(f"| {m} | {res[m + '_ms']:.1f} | {res[m + '_gflop']:.3f} | {source[m]} |")
        for unit, name in (("ms", "time"), ("gflop", "compute")):
            print(f"{name}: LAWA/Joint = {res['lawa_' + unit] / res['joint_' + unit]:.3f} (paper 0.571), "
                  f"LAWA/Fast = {res['lawa_' + unit] / res['fast_' + unit]:.3f} (paper 1.72)")
        train.write_json(os.path.join(out, "latency.json"), res)
        if a.json:
            print(json.dumps(res))
        return 0
    models = find_policies(a.runs, modes)
    if a.heading:
        res = {m: {} for m in list(models) + ["blind"]}
        for split, s0 in (("held_out", a.seed), ("training", 0)):
            for m in res:
                res[m][split] = {}
            for t in tasks:
                pol, blind = heading_agreement(models, t, range(s0, s0 + a.episodes))
                for m, v in {**pol, "blind": blind}.items():
                    res[m][split][t] = v
        print("| policy | seeds | " + " | ".join(tasks) + " |\n|---|---|" + "---|" * len(tasks))
        for m, r in res.items():
            for split, per in r.items():
                print(f"| {m} | {split} | " + " | ".join(f"{per[t]:.2f}" for t in tasks) + " |")
        train.write_json(os.path.join(out, "heading.json"), res)
        if a.json:
            print(json.dumps(res))
        return 0
    if a.imagine:
        for path in imagine(models, a.runs, os.path.join(out, "imagine"), tasks, a.seed):
            print("wrote", path)
        return 0
    summary, md = {}, []
    if a.latent_intervention:
        if "lawa" not in models:
            raise FileNotFoundError(f"--latent-intervention needs a lawa policy at {a.runs}/lawa/ckpt.pt")
        lawa = {"lawa": models["lawa"]}
        hooks = latent_hooks(lawa["lawa"].cfg, a.sigma)
        records = []
        for name in ("unperturbed", a.latent_intervention):
            recs = evaluate_success(lawa, tasks, a.episodes, a.seed, latent_hook=hooks[name], desc=f"lawa {name}",
                                    exec_steps=a.exec_steps)
            for r in recs:
                r["intervention"] = name
            records += recs
            summary[name] = aggregate(recs)["lawa"]["average"]["pc_success"]
        md.append("### Latent-action interventions (Table 5)\n\n| input | SR (%) |\n|---|---|\n"
                  + "".join(f"| {k} | {v:.1f} |\n" for k, v in summary.items()))
        name = f"intervention_{a.latent_intervention}"
    elif perturbs:
        records = []
        for x in perturbs:
            recs = evaluate_success(models, tasks, a.episodes, a.seed, x, a.severity, desc=f"perturb {x}",
                                    videos_dir=os.path.join(out, "videos"), videos_per=min(a.videos, 1),
                                    exec_steps=a.exec_steps)
            records += recs
            for mode, per in aggregate(recs).items():
                summary.setdefault(mode, {})[x] = per["average"]["pc_success"]
        for mode in summary:
            s = [r["success"] for r in records if r["mode"] == mode]
            summary[mode]["total"] = 100 * float(np.mean(s))
        cols = perturbs + ["total"]
        md.append("### Zero-shot robustness (Table 2)\n\n| mode | " + " | ".join(cols) + " |\n|---|"
                  + "---|" * len(cols) + "\n" + "".join(
                      f"| {m} | " + " | ".join(f"{v[c]:.1f}" for c in cols) + " |\n" for m, v in summary.items())
                  + f"\nSuccess (%), severity {a.severity}, {a.episodes} episodes per task, mode and perturbation.\n")
        name = "perturb"
    else:
        records = evaluate_success(models, tasks, a.episodes, a.seed, videos_dir=os.path.join(out, "videos"),
                                   videos_per=a.videos, exec_steps=a.exec_steps)
        agg = aggregate(records)
        md.append(table(agg, "Success (Table 1)"))
        md.append(grasp_table(records))
        bar_chart(agg, os.path.join(out, "success.png"))
        summary = {m: {"average": per["average"]["pc_success"] / 100,
                       **{t: per[t]["pc_success"] / 100 for t in tasks}} for m, per in agg.items()}
        name = "eval"
    text = "\n".join(md)
    print(text)
    info = {"per_episode": records, "aggregated": aggregate(records) if records else {}, "summary": summary,
            "episodes": a.episodes, "seed": a.seed, "exec_steps": a.exec_steps}
    train.write_json(os.path.join(out, f"{name}_info.json"), info)
    md_path = os.path.join(out, "results.md" if name == "eval" else f"{name}_results.md")
    train.write_text(md_path, text + "\n")
    if a.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
