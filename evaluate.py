"""Evaluation: the paper's experiments at CPU scale (Experiments; Tables 1, 2, 5, 6
and Figure 7), side by side for fast / joint / lawa.

  python evaluate.py                               # Table 1: success per task, 95% intervals
  python evaluate.py --latency                     # Table 6: per-chunk latency, interleaved
  python evaluate.py --perturb all                 # Table 2: zero-shot robustness
  python evaluate.py --latent-intervention gaussian   # Table 5 (or: shuffle)
  python evaluate.py --imagine                     # imagined intentions + Figure 7 attention
  python evaluate.py --tokenizer                   # held-out tokenizer metrics

Outputs go to runs/eval/ (eval_info.json, results.md, success.png, videos/).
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
    for t in range(env.max_steps):
        if not queue:
            chunk = model.predict_action_chunk(obs, obs["instruction"], generator=g, latent_hook=hook)[0]
            queue = list(chunk[:exec_steps])
        if record:
            frames.append(np.concatenate([obs["base"], obs["wrist"]], 1))
        obs, _, terminated, truncated, info = env.step(queue.pop(0))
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
    return {"success": success, "steps": t + 1, "unstable": unstable, "frames": frames if record else None}


def write_video(path, frames, fps=10, scale=4):
    """mp4 (mp4v) that OpenCV reads back; written to a temp file, then renamed."""
    import cv2
    h, w = frames[0].shape[:2]
    tmp = path[:-4] + ".tmp.mp4"
    vw = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w * scale, h * scale))
    for f in frames:
        vw.write(cv2.resize(f, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)[..., ::-1])
    vw.release()
    os.replace(tmp, path)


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
                     videos_dir=None, videos_per=1, desc="eval"):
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
                r = rollout(model, task, seed, perturbation, severity, hook, record=rec)
                if rec:
                    os.makedirs(videos_dir, exist_ok=True)
                    tag = "" if perturbation == "none" else f"_{perturbation}"
                    write_video(os.path.join(videos_dir, f"{mode}_{task}{tag}_seed{seed}.mp4"), r["frames"])
                records.append({"mode": mode, "task": task, "seed": seed, "success": bool(r["success"]),
                                "steps": r["steps"], "unstable": r["unstable"], "perturbation": perturbation})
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
    fig.tight_layout()
    fig.savefig(path[:-4] + ".tmp.png", dpi=110)
    os.replace(path[:-4] + ".tmp.png", path)
    plt.close(fig)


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


def latency(runs, n=30):
    """End to end (observation in, action chunk out) at the default config; random
    weights where no checkpoint exists: latency does not depend on the weights."""
    env = xarm_env.make_env("pick_place")
    obs, _ = env.reset(seed=xarm_env.EVAL_SEED_OFFSET)
    env.close()
    vocab = xarm_env.instruction_vocabulary()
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
    res = measure_latency(fns, n=n)
    return {f"{m}_ms": v for m, v in res.items()}, source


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
            written.append(path)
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
            for _ in range(10):  # a few steps in, once the arm is moving
                obs, *_ = env.step(model.predict_action_chunk(obs, obs["instruction"])[0][0])
            env.close()
            _, out = model.predict_action_chunk(obs, obs["instruction"], return_all=True, need_weights=True,
                                                generator=torch.Generator().manual_seed(seed))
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
        cv2.imwrite(path[:-4] + ".tmp.png", img[..., ::-1])
        os.replace(path[:-4] + ".tmp.png", path)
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
    sources = tok.load_sources(os.path.join(data, "robot"), os.path.join(data, "ego"), split="val",
                               use_ego="ego" in trained)
    for s in sources:  # the strides and weights the tokenizer was trained with
        if s.name in trained:
            s.stride, s.weight = trained[s.name]["stride"], trained[s.name]["weight"]
        else:
            s.weight = 1.0 / len(sources)
    sampler = tok.ClipSampler(sources, model.cfg.clip_frames, seed=123)
    torch.manual_seed(0)
    return tok.evaluate_tokenizer(model, sampler, batches=batches)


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
    p.add_argument("--videos", type=int, default=1, help="rollout videos per mode and task")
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
    out = a.out or os.path.join(a.runs, "eval")
    torch.set_num_threads(max(1, torch.get_num_threads()))
    try:
        return run(a, modes, tasks, perturbs, out)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def run(a, modes, tasks, perturbs, out):
    os.makedirs(out, exist_ok=True)
    if a.tokenizer:
        res = tokenizer_metrics(a.tokenizer_ckpt or os.path.join(a.runs, "tokenizer", "ckpt.pt"), a.data)
        for k, v in res.items():
            print(f"{k:<12} {v:.4f}")
        train.write_json(os.path.join(out, "tokenizer_metrics.json"), res)
        if a.json:
            print(json.dumps(res))
        return 0
    if a.latency:
        res, source = latency(a.runs, a.latency_chunks)
        print("| mode | latency per chunk (ms) | weights |\n|---|---|---|")
        for m in wam.MODES:
            print(f"| {m} | {res[m + '_ms']:.1f} | {source[m]} |")
        print(f"LAWA/Joint = {res['lawa_ms'] / res['joint_ms']:.3f} (paper 0.571), "
              f"LAWA/Fast = {res['lawa_ms'] / res['fast_ms']:.3f} (paper 1.72)")
        train.write_json(os.path.join(out, "latency.json"), res)
        if a.json:
            print(json.dumps(res))
        return 0
    models = find_policies(a.runs, modes)
    if a.imagine:
        for path in imagine(models, a.runs, os.path.join(out, "imagine"), tasks, a.seed):
            print("wrote", path)
        return 0
    summary, md = {}, []
    if a.latent_intervention:
        if "lawa" not in models:
            raise FileNotFoundError(f"--latent-intervention needs a lawa policy at {a.runs}/lawa/ckpt.pt")
        lawa = {"lawa": models["lawa"]}
        hooks = {"unperturbed": None,
                 "gaussian": (lambda g: wam.gaussian_latent_hook(a.sigma, g)),
                 "shuffle": (lambda g: wam.shuffle_latent_hook(lawa["lawa"].cfg, g))}
        records = []
        for name in ("unperturbed", a.latent_intervention):
            recs = evaluate_success(lawa, tasks, a.episodes, a.seed, latent_hook=hooks[name], desc=f"lawa {name}")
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
                                    videos_dir=os.path.join(out, "videos"), videos_per=min(a.videos, 1))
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
                                   videos_per=a.videos)
        agg = aggregate(records)
        md.append(table(agg, "Success (Table 1)"))
        bar_chart(agg, os.path.join(out, "success.png"))
        summary = {m: {"average": per["average"]["pc_success"] / 100,
                       **{t: per[t]["pc_success"] / 100 for t in tasks}} for m, per in agg.items()}
        name = "eval"
    text = "\n".join(md)
    print(text)
    info = {"per_episode": records, "aggregated": aggregate(records) if records else {}, "summary": summary,
            "episodes": a.episodes, "seed": a.seed}
    train.write_json(os.path.join(out, f"{name}_info.json"), info)
    md_path = os.path.join(out, "results.md" if name == "eval" else f"{name}_results.md")
    with open(md_path + ".tmp", "w") as f:
        f.write(text + "\n")
    os.replace(md_path + ".tmp", md_path)
    if a.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
