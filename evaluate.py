"""Evaluation: the paper's experiments at CPU scale (Experiments; Tables 1, 2, 5, 6
and Figure 7), side by side for fast / joint / lawa.

  python evaluate.py                               # Table 1: success per task, 95% intervals,
                                                   #   and where each first grasp went
  python evaluate.py --latency                     # Table 6: per-chunk latency, interleaved
  python evaluate.py --perturb all                 # Table 2: zero-shot robustness
  python evaluate.py --latent-intervention gaussian   # Table 5 (or: shuffle)
  python evaluate.py --imagine                     # imagined intentions + Figure 7 attention
  python evaluate.py --tokenizer                   # tokenizer metrics, action probe (experiments/tokenizer_probe.py)
  python evaluate.py --heading                     # first-chunk heading (experiments/heading.py)

Outputs go to runs/eval/ (eval_info.json, results.md, success.png, videos/).
experiments/study.py trains and runs all of the above (`python evaluate.py --study`
is an alias of it); `--tokenizer` and `--heading` run experiments/tokenizer_probe.py and
experiments/heading.py, diagnostics beside the paper's tables.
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

import train
import wam
import xarm_env

DEFAULT_EPISODES = 20  # per mode and task: 3 modes x 4 tasks x 20 fits in 10 minutes on 2 cores
EXEC_STEPS = 2         # actions executed per predicted chunk of 8 (receding horizon; at 4 one LAWA's insert fell 66% -> 36%)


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


def latent_hooks(cfg, sigma=1.0):
    """Table 5's inputs: {name: (generator -> hook on the model-visible latent) or None}."""
    return {"unperturbed": None, "gaussian": lambda g: wam.gaussian_latent_hook(sigma, g),
            "shuffle": lambda g: wam.shuffle_latent_hook(cfg, g)}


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


def rate(successes):
    """Success (%) of a list of booleans, its count and 95% Wilson interval."""
    return {"pc_success": 100 * float(np.mean(successes)), "n": len(successes),
            "ci95": [100 * x for x in wilson_interval(sum(successes), len(successes))]}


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
                 f"whose target rose (the drawer handle: was pulled) at least {carried_mm:.0f} mm.\n")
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
    (latency does not depend on the weights); loaded once for every row of Table 6."""
    vocab = train.instruction_vocabulary()
    models, source = {}, {}
    for mode in wam.MODES:
        path = os.path.join(runs, mode, "ckpt.pt")
        if os.path.exists(path):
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
# Looking inside: imagined intentions and action-to-vision attention (Figure 7)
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
    return written


def attention_maps(models, out_dir, tasks, seed):
    """Figure 7: the action tokens' last-layer attention over the base-camera tokens (the
    first 16 obs tokens), for fast and lawa, a few steps into an episode of each task."""
    import cv2
    os.makedirs(out_dir, exist_ok=True)
    written, tiles = [], []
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
# Command line: one function per table, chosen by the flag that names it
# ----------------------------------------------------------------------------
def tokenizer_table(a, out):
    from experiments import tokenizer_probe
    return tokenizer_probe.tokenizer_table(a.tokenizer_ckpt or os.path.join(a.runs, "tokenizer", "ckpt.pt"), a.data, out)


def table6(a, out):
    """Per-chunk latency at batch 1 and at --latency-batch, eager (and compiled with --compile)."""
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
    print(f"| setting ({a.device}) | fast ms | joint ms | lawa ms | LAWA/Joint (paper 0.571) | LAWA/Fast (paper 1.72) | "
          "per mode: o_t ms, ms and torch operators per denoising step |\n|---|---|---|---|---|---|---|")
    for key, r in res.items():
        r["lawa_joint"], r["lawa_fast"] = r["lawa_ms"] / r["joint_ms"], r["lawa_ms"] / r["fast_ms"]
        parts = "; ".join(f"{m} {r[m + '_obs_ms']:.1f}, {r[m + '_step_ms']:.2f}, {r.get(m + '_step_ops', 'compiled')}"
                          for m in wam.MODES)
        print(f"| {key} | {r['fast_ms']:.1f} | {r['joint_ms']:.1f} | {r['lawa_ms']:.1f} | {r['lawa_joint']:.3f} | "
              f"{r['lawa_fast']:.3f} | {parts} |")
        if "fast_gflop" in r:  # compute: hardware-independent, unlike the milliseconds
            print(f"| {key}: GFLOP per chunk | {r['fast_gflop']:.3f} | {r['joint_gflop']:.3f} | {r['lawa_gflop']:.3f} | "
                  f"{r['lawa_gflop'] / r['joint_gflop']:.3f} | {r['lawa_gflop'] / r['fast_gflop']:.3f} | |")
    print("weights: " + ", ".join(f"{m} {s}" for m, s in source.items()))
    train.write_json(os.path.join(out, "latency.json"), res)
    return res


def heading_table(a, out):
    from experiments import heading
    return heading.heading_table(find_policies(a.runs, a.modes), a.tasks, a.episodes, a.seed, out)


def figure7(a, out):
    models = find_policies(a.runs, a.modes)
    written = []
    if "lawa" in models:
        tokenizer = train.load_tokenizer(train.load_checkpoint(os.path.join(a.runs, "lawa", "ckpt.pt"))["tokenizer"])
        written += imagined_intentions(models["lawa"], tokenizer, os.path.join(out, "imagine"), a.tasks, a.seed)
    written += attention_maps(models, os.path.join(out, "imagine"), a.tasks, a.seed)
    for path in written:
        print("wrote", path)
    return {"written": written}


def table5(a, out):
    models = find_policies(a.runs, a.modes)
    if "lawa" not in models:
        raise FileNotFoundError(f"--latent-intervention needs a lawa policy at {a.runs}/lawa/ckpt.pt")
    lawa = {"lawa": models["lawa"]}
    hooks = latent_hooks(lawa["lawa"].cfg, a.sigma)
    records, summary = [], {}
    for name in ("unperturbed", a.latent_intervention):
        recs = evaluate_success(lawa, a.tasks, a.episodes, a.seed, latent_hook=hooks[name], desc=f"lawa {name}",
                                exec_steps=a.exec_steps)
        for r in recs:
            r["intervention"] = name
        records += recs
        summary[name] = aggregate(recs)["lawa"]["average"]["pc_success"]
    md = ("### Latent-action interventions (Table 5)\n\n| input | SR (%) |\n|---|---|\n"
          + "".join(f"| {k} | {v:.1f} |\n" for k, v in summary.items()))
    return write_rollouts(a, out, f"intervention_{a.latent_intervention}", records, summary, md)


def table2(a, out):
    models = find_policies(a.runs, a.modes)
    records, summary = [], {}
    for x in a.perturb:
        recs = evaluate_success(models, a.tasks, a.episodes, a.seed, x, a.severity, desc=f"perturb {x}",
                                videos_dir=os.path.join(out, "videos"), videos_per=min(a.videos, 1),
                                exec_steps=a.exec_steps)
        records += recs
        for mode, per in aggregate(recs).items():
            summary.setdefault(mode, {})[x] = per["average"]["pc_success"]
    for mode in summary:
        summary[mode]["total"] = 100 * float(np.mean([r["success"] for r in records if r["mode"] == mode]))
    cols = a.perturb + ["total"]
    md = ("### Zero-shot robustness (Table 2)\n\n| mode | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols)
          + "\n" + "".join(f"| {m} | " + " | ".join(f"{v[c]:.1f}" for c in cols) + " |\n" for m, v in summary.items())
          + f"\nSuccess (%), severity {a.severity}, {a.episodes} episodes per task, mode and perturbation.\n")
    return write_rollouts(a, out, "perturb", records, summary, md)


def table1(a, out):
    models = find_policies(a.runs, a.modes)
    records = evaluate_success(models, a.tasks, a.episodes, a.seed, videos_dir=os.path.join(out, "videos"),
                               videos_per=a.videos, exec_steps=a.exec_steps)
    agg = aggregate(records)
    md = table(records, "Success (Table 1)")
    bar_chart(agg, os.path.join(out, "success.png"))
    summary = {m: {"average": per["average"]["pc_success"] / 100,
                   **{t: per[t]["pc_success"] / 100 for t in a.tasks}} for m, per in agg.items()}
    return write_rollouts(a, out, "eval", records, summary, md)


def write_rollouts(a, out, name, records, summary, md):
    """Print a rollout table; write <name>_info.json (every episode) and its markdown."""
    print(md)
    info = {"per_episode": records, "aggregated": aggregate(records) if records else {}, "summary": summary,
            "episodes": a.episodes, "seed": a.seed, "exec_steps": a.exec_steps}
    train.write_json(os.path.join(out, f"{name}_info.json"), info)
    train.write_text(os.path.join(out, "results.md" if name == "eval" else f"{name}_results.md"), md + "\n")
    return summary


# The flag that selects each table (checked in this order); none of them: Table 1.
COMMANDS = (("tokenizer", tokenizer_table), ("latency", table6), ("heading", heading_table), ("imagine", figure7),
            ("latent_intervention", table5), ("perturb", table2))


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
    p.add_argument("--latency-batch", type=int, default=8, help="with --latency: a second row at this batch size")
    p.add_argument("--compile", action="store_true", help="with --latency: also time torch.compile'd denoising steps")
    p.add_argument("--device", default="cpu", help="torch device for --latency (cpu, cuda)")
    p.add_argument("--perturb", default="", help="Table 2: comma-separated perturbations or 'all'")
    p.add_argument("--severity", type=float, default=1.0, help="perturbation severity in [0, 1]")
    p.add_argument("--latent-intervention", default="", choices=["", "gaussian", "shuffle"],
                   help="Table 5: perturb LAWA's model-visible latent state")
    p.add_argument("--sigma", type=float, default=1.0, help="std of the Gaussian latent intervention")
    p.add_argument("--imagine", action="store_true", help="decode LAWA's imagined intentions; attention maps")
    p.add_argument("--tokenizer", action="store_true", help="held-out tokenizer metrics and the action probe")
    p.add_argument("--tokenizer-ckpt", default="", help="tokenizer checkpoint (default <runs>/tokenizer/ckpt.pt)")
    p.add_argument("--data", default="data", help="data root (for --tokenizer)")
    p.add_argument("--heading", action="store_true", help="first-chunk heading agreement with the expert, "
                   "on --episodes held-out and as many training seeds")
    p.add_argument("--videos", type=int, default=1, help="rollout videos per mode and task")
    p.add_argument("--exec-steps", type=int, default=EXEC_STEPS, help="actions executed per predicted chunk")
    p.add_argument("--study", action="store_true", help="alias of python experiments/study.py (every comparison of the paper, "
                   "trained and evaluated into --out, default results/)")
    p.add_argument("--study-budget", default="default", help="with --study: experiments/study.py's --budget")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    if a.study:
        from experiments import study
        return study.main(["--budget", a.study_budget, "--out", a.out or "results", "--data", a.data])
    a.modes = [m for m in a.modes.split(",") if m]
    a.tasks = [t for t in a.tasks.split(",") if t]
    a.perturb = list(xarm_env.PERTURBATIONS) if a.perturb == "all" else [x for x in a.perturb.split(",") if x]
    for kind, given, known, also in (("mode", a.modes, wam.MODES, ""), ("task", a.tasks, xarm_env.TASKS, ""),
                                     ("perturbation", a.perturb, xarm_env.PERTURBATIONS, " or all")):
        for x in given:
            if x not in known:
                p.error(f"unknown {kind} {x!r}; choose from {', '.join(known)}{also}")
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if not 1 <= a.exec_steps <= wam.WAMConfig.horizon:
        p.error(f"--exec-steps must be in [1, {wam.WAMConfig.horizon}], got {a.exec_steps}")
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    torch.set_num_threads(max(1, torch.get_num_threads()))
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
