"""Evaluation: the paper's closed-loop experiments at CPU scale (Experiments; Tables 1,
2 and 3, numbered as in the paper), side by side for fast / joint / lawa.

  python evaluate.py                               # Table 1: success per task, 95% intervals,
                                                   #   and where each first grasp went
  python evaluate.py --split test --episodes 50    # the same on the test seeds (final tables only)
  python evaluate.py --perturb all                 # Table 2: zero-shot robustness
  python evaluate.py --latent-intervention all     # Table 3: Gaussian, shuffle, the oracle (clean, noised)
  python evaluate.py --compare A.json@mode=lawa B.json@mode=fast   # paired difference, same episodes

rollout() below is one episode, written out; batched.py runs many at once with the same
outcome per seed. Table 5 (latency) and Figure 4 (attention, imagined intentions) are
experiments/latency.py and experiments/figure4.py. Outputs go to runs/eval/
(eval_info.json, results.md, success.png, videos/). experiments/ imports this file,
never the other way round.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch

import batched
import files
import stats
import tokenizer as tok
import wam
import xarm_env
from batched import EXEC_STEPS, NUM_ENVS, WORKERS

DEFAULT_EPISODES = 20  # per mode and task


def rollout(policy, env, seed, exec_steps=EXEC_STEPS, record=False, latent_view=None):
    """One closed-loop episode: reset `env` to the layout of `seed`, then predict a chunk
    of H actions from the current observation, execute its first `exec_steps`, and
    predict again, until the task succeeds, the physics goes unstable or time runs out.
    The policy's flow noise comes from a generator seeded by the episode's seed, so
    this is exactly one slot of batched.rollouts (tests/test_batched_eval.py)."""
    episode = batched.Episode(env.task, seed, batched.env_result(env, seed=seed), record)
    while True:
        chunk = batched.policy_chunks(policy, [episode.obs], [episode.generator], latent_view)[0]  # (H, A)
        episode.queue = list(chunk[:exec_steps])
        for _ in range(exec_steps):
            if episode.observe(batched.env_result(env, action=episode.next_action())):
                return episode.result()


# ----------------------------------------------------------------------------
# Table 3's interventions on the model-visible latent state (wam.sample's latent_view)
# ----------------------------------------------------------------------------
def gaussian_view(sigma, generators):
    """'Gaussian': isotropic noise of std sigma on the latent state, in the normalised units
    the latent expert denoises (unit std per channel), drawn afresh at every step."""
    return lambda i, y, tau: (y + sigma * wam.gaussian(y.shape, generators, y.device), tau)


def shuffle_view(cfg, generators):
    """'Temporal shuffle': the latent transitions in another order (never the identity),
    a permutation per row from its own generator at every step."""
    F_, L = cfg.video_frames, cfg.latent_tokens

    def permutation(g):
        perm = torch.randperm(F_, generator=g)
        return perm.roll(1) if torch.equal(perm, torch.arange(F_)) else perm

    def view(i, y, tau):
        y = y.view(y.shape[0], F_, L, -1)                                             # (B, F, L, d_q)
        y = torch.stack([row[permutation(g)] for row, g in zip(y, generators)])
        return y.flatten(1, 2), tau
    return view


def given_view(model, latent, tau=0.0):
    """The oracle: latent actions l (B, F, L, d_q) in codebook units shown in place of the
    imagined ones, clean (tau = 0) or, with tau None, on the forward path at the latent's
    own flow time: (1 - tau) l + tau eps, eps the chunk's initial latent noise."""
    shown = ((latent - model.latent_mean) / model.latent_std).flatten(1, 2)            # (B, F*L, d_q)
    first = {}

    def view(i, y, t):
        if tau is not None:
            return shown, float(tau)
        eps = first.setdefault("eps", y)  # at step 0 the latent state is the initial noise
        return (1 - t) * shown + t * eps, t
    return view


def oracle_latents(tokenizer, kind="code"):
    """The oracle's latents: the frozen tokenizer's latent actions of the expert's future,
    of the kind the policy was trained on (as data.latent_targets makes its targets):
    (n, F+1, H, W, 3) uint8 -> (n, F, L, d_q)."""
    def encode(frames):
        return tokenizer.encode(tok.frames_to_float(frames), kind)[1]
    return encode


# Table 3's rows beside the unperturbed one: the paper's two, then the expert's true future
# given clean (oracle) or on the forward path (oracle_noised). Each: (generators, the
# oracle's latents or None) -> a latent_view.
LATENT_VIEWS = {"gaussian": lambda model, sigma: lambda gens, _: gaussian_view(sigma, gens),
                "shuffle": lambda model, sigma: lambda gens, _: shuffle_view(model.cfg, gens),
                "oracle": lambda model, sigma: lambda gens, latent: given_view(model, latent, 0.0),
                "oracle_noised": lambda model, sigma: lambda gens, latent: given_view(model, latent, None)}
INTERVENTIONS = tuple(LATENT_VIEWS)
ORACLE_ROWS = ("oracle", "oracle_noised")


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


def policy_tokenizer(policy_path, state):
    """The tokenizer a LAWA policy trained with: its run directory beside the policy's
    (runs/<mode>/ckpt.pt -> runs/<tokenizer run>/ckpt.pt), wherever the runs now live and
    whatever the working directory; the recorded path where no such sibling exists."""
    recorded = state.get("tokenizer")
    if not recorded:
        raise ValueError(f"{policy_path} records no tokenizer (not a lawa policy?)")
    runs = os.path.dirname(os.path.dirname(os.path.abspath(policy_path)))
    sibling = os.path.join(runs, os.path.basename(os.path.dirname(recorded)), "ckpt.pt")
    return sibling if os.path.exists(sibling) else recorded


def policy_from(path):
    """The EMA policy of a checkpoint; it keeps the checkpoint's path and hash, and those of
    the pre-trained checkpoints it started from, in .source (for the result files), and
    for LAWA where the tokenizer it was trained on now lives."""
    model, state = wam.WorldActionModel.from_checkpoint(path)
    if not state.get("done"):
        print(f"warning: {path} is from an unfinished run; evaluating it anyway", file=sys.stderr)
    model.source = {"path": os.path.abspath(path), "sha256": files.file_hash(path), "done": bool(state.get("done")),
                    "parents": state.get("parents", {})}  # the pre-trained checkpoints it started from, hashed
    if model.cfg.mode == "lawa":
        model.source["tokenizer"] = os.path.abspath(policy_tokenizer(path, state))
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


def evaluate_success(models, tasks, episodes, seed0, perturbation="none", severity=1.0, latent_view=None,
                     videos_dir=None, videos_per=1, desc="eval", exec_steps=EXEC_STEPS, num_envs=None, workers=WORKERS,
                     timing=None, oracle=None):
    """Every (mode, task, episode), episodes of a task `num_envs` at a time. latent_view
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

    with batched.EnvPool(workers, perturbation=perturbation, severity=severity) as pool:
        for mode, model in models.items():
            view, given = (latent_view, oracle) if mode == "lawa" else (None, None)
            for task in tasks:
                seeds = [seed0 + i for i in range(episodes)]
                recorded = seeds[:videos_per] if videos_dir is not None else []
                results = batched.rollouts(model, task, seeds, perturbation, severity, view, recorded, exec_steps,
                                           num_envs, timing=timing, on_done=done, pool=pool, oracle=given)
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
# Command line: one function per table, chosen by the flag that names it
# ----------------------------------------------------------------------------
def intervention_rows(model, tasks, episodes, seed0, rows, sigma=1.0, **rollout):
    """Table 3's rollouts: one LAWA policy on the same seeds for each row ("unperturbed"
    or one of INTERVENTIONS). Returns its records (each naming its row) and {row: SR %}."""
    oracle = None
    if set(rows) & set(ORACLE_ROWS):  # the tokenizer the policy was trained on, found beside it
        oracle = oracle_latents(tok.LatentActionTokenizer.from_checkpoint(model.source["tokenizer"]),
                                model.cfg.latent_target)
    records, summary = [], {}
    for name in rows:
        view = LATENT_VIEWS[name](model, sigma) if name in LATENT_VIEWS else None
        recs = evaluate_success({"lawa": model}, tasks, episodes, seed0, latent_view=view, desc=f"lawa {name}",
                                oracle=oracle if name in ORACLE_ROWS else None, **rollout)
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
COMMANDS = (("compare", compare_table), ("latent_intervention", table3), ("perturb", table2))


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
    p.add_argument("--perturb", default="", help="Table 2: comma-separated perturbations or 'all'")
    p.add_argument("--severity", type=float, default=1.0, help="perturbation severity in [0, 1]")
    p.add_argument("--latent-intervention", default="", help="Table 3: comma-separated rows beside the unperturbed "
                   f"one, or 'all': {', '.join(INTERVENTIONS)} (perturb LAWA's model-visible latent state, or give it "
                   "the expert's true future latents)")
    p.add_argument("--sigma", type=float, default=1.0, help="std of the Gaussian latent intervention")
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
