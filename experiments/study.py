"""The study: every comparison of the paper at CPU scale, trained and evaluated by one
resumable command (Experiments: Tables 1-6 and Figure 5; Table 7 and Figure 4 are evaluate.py commands).

  python experiments/study.py                 # about 3 hours on 2 cores: results/study.md, .json, .png
  python experiments/study.py --budget tiny   # the whole pipeline in a minute (the tests use it)

Each policy of a table cell is trained once (train.py's stages, called directly) and
evaluated with evaluate.py's functions on held-out seeds; finished cells are skipped on
a rerun, so an interrupted study resumes where it stopped.

Its budget is smaller than a single default run's: 3 seeds x 2 data fractions x 3 modes
of 700 policy steps each (the default `python train.py` trains 2500), so its cells
compare the modes with each other at that budget; Table 1 in the README is the default
run. "About 3 hours" was measured on an earlier machine about 2.5x faster than the
latest one (the README's training budget).
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import evaluate  # noqa: E402  (after the path: run as python experiments/study.py)
import files  # noqa: E402
from experiments.heading import heading_agreement  # noqa: E402
import train  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402

# Step and episode budgets per study preset. "default" is sized for 3 hours on 2 cores
# (the sizes in `STUDY_BUDGETS`); "tiny" is for the tests.
STUDY_BUDGETS = {
    "default": dict(preset="default", seeds=(0, 1, 2), tasks=xarm_env.TASKS, tokenizer_steps=500,
                    video_steps=300, policy_steps=700, episodes=6, heading_episodes=20, perturb_episodes=2,
                    latency_chunks=30, workers=evaluate.WORKERS),
    "tiny": dict(preset="tiny", seeds=(0,), tasks=("drawer",), tokenizer_steps=0, video_steps=0,
                 policy_steps=0, episodes=1, heading_episodes=1, perturb_episodes=1, latency_chunks=3,
                 workers=0),  # envs stepped in-process: a worker's start costs more than 1-episode cells
}
FEW_SHOT = 0.1
# The paper's numbers (RoboCasa, Tables 1, 4 and 6), printed beside ours.
PAPER = {"table1": {("fast", FEW_SHOT): 56.0, ("fast", 1.0): 76.3, ("joint", FEW_SHOT): 64.1,
                    ("joint", 1.0): 78.8, ("lawa", FEW_SHOT): 65.6, ("lawa", 1.0): 80.8},
         "table4_noego": {("fast", FEW_SHOT): 54.5, ("fast", 1.0): 74.6, ("joint", FEW_SHOT): 63.1,
                          ("joint", 1.0): 78.3, ("lawa", FEW_SHOT): 59.7, ("lawa", 1.0): 76.3},
         "table6": {"none": (54.5, 74.6), "+LA": (59.7, 76.3), "+LA+EP": (64.8, 79.3),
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
        "table4": {(m, f, ego): cell(m, fraction=f, no_ego=not ego) for f in settings for m in wam.MODES
                   for ego in (False, True)},
        "figure5": {(m, e): cell(m, ego_fraction=e) for m in ("fast", "lawa") for e in (0.1, 0.5, 1.0)},
        # Table 6's auxiliary losses shape the latent, as in the paper (aux_grad = 1).
        "table6": {(row, f): cell(m, fraction=f, **kw) for f in settings for row, m, kw in (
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
            jobs[train.tokenizer_name(train.make_config(stage="tokenizer", **aux, **ego))] = dict(
                stage="tokenizer", **aux, **ego)
    return jobs


def study(out, budget_name="default", data="data", only=None):
    """Train and evaluate every cell (or the cells named in `only`), then latency,
    interventions and perturbations on the full-data cells among them; write
    <out>/study.json, study.md and plots. Finished work is skipped on a rerun."""
    b = STUDY_BUDGETS[budget_name]
    cells, tables = study_plan(b["seeds"])
    if only:
        unknown = sorted(set(only) - set(cells))
        if unknown:
            raise ValueError(f"unknown study cell(s) {', '.join(unknown)}; the plan's: {', '.join(cells)}")
        cells = {n: c for n, c in cells.items() if n in only}
    runs, cell_dir = os.path.join(out, "runs"), os.path.join(out, "cells")
    os.makedirs(cell_dir, exist_ok=True)
    common = {"preset": b["preset"], "runs": runs, "data": data}
    # (name, estimated seconds, function) for every job; estimates only drive the ETA.
    jobs = []
    for name, j in _pretraining_jobs(cells).items():
        # measured steps/s (the faster machine, benchmark version 3): tokenizer 3.1, video 4.6
        steps = b[j["stage"] + "_steps"]
        jobs.append((f"pretrain {name}", steps / 3.1 if j["stage"] == "tokenizer" else steps / 4.6,
                     lambda name=name, j=j, steps=steps: _pretrain(name, {**common, **j, "steps": steps})))
    for name, c in cells.items():
        # measured (the faster machine, benchmark version 3, 2 actions executed per
        # chunk): policy steps/s per mode, loading (latent targets for lawa), about 1.8 s
        # per evaluated episode, 0.2 s per heading seed
        est = b["policy_steps"] / {"fast": 3.4, "joint": 3.5, "lawa": 2.7}[c["mode"]]
        est += (25 if c["mode"] == "lawa" else 10) + len(b["tasks"]) * (1.8 * b["episodes"] + 0.2 * b["heading_episodes"])
        jobs.append((f"cell {name}", est, lambda name=name, c=c: _study_cell(name, c, b, common, cell_dir)))
    # Latency does not depend on the weights: random-init models at the default config
    # (no <runs>/<mode>/ckpt.pt exists under the study's runs, which are named by cell).
    jobs.append(("latency", 20, lambda: _study_extra(
        out, "latency", lambda: evaluate.latency(evaluate.latency_models(runs)[0], b["latency_chunks"]))))
    # Tables 2 and 3 run on the full-data cells present: seed 0 of each mode, every LAWA seed.
    full = {m: name for m in wam.MODES if (name := tables["table1"][(m, 1.0)][0]) in cells}
    lawa_full = [n for n in tables["table1"][("lawa", 1.0)] if n in cells]
    for kind in ("gaussian", "shuffle") if lawa_full else ():
        jobs.append((f"latent {kind}", 2.2 * len(b["tasks"]) * b["episodes"] * len(lawa_full),  # 2.2 s per episode (LAWA's unperturbed rate)
                     lambda kind=kind: _study_extra(out, f"intervention_{kind}", lambda: _study_intervention(
                         lawa_full, kind, b, out))))
    # 2.5 s per perturbed episode (the modes' unperturbed 1.8 s on average, raised: perturbed episodes fail, so run longer)
    if full:
        jobs.append(("perturbations", 2.5 * len(full) * len(xarm_env.PERTURBATIONS) * len(b["tasks"]) * b["perturb_episodes"],
                     lambda: _study_extra(out, "perturb", lambda: _study_perturb(full, b, runs))))
    remaining = sum(e for _, e, _ in jobs)
    # Seconds spent per job, summed over every run of the command (a resumed job adds
    # its new time), so the study's total cost is known however often it was interrupted.
    timing_path = os.path.join(out, "timing.json")
    timing = files.read_json(timing_path) if os.path.exists(timing_path) else {}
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
            files.write_json(timing_path, timing)
            ran_est, ran_s = ran_est + est, ran_s + dt
        if interrupted:
            print(f"study interrupted at {name}; rerun the same command to resume", file=sys.stderr)
            return 130
        eta = remaining * (ran_s / ran_est if ran_est else 1.0)
        print(f"[study {i + 1}/{len(jobs)}] {name}: {dt:.0f} s; elapsed {(time.time() - t0) / 60:.1f} min, "
              f"ETA {eta / 60:.1f} min", file=sys.stderr)
    results = study_results(out, cells, tables, b)
    return 0 if results else 1


def _pretrain(name, fields):
    path = os.path.join(fields["runs"], name, "ckpt.pt")
    if not (os.path.exists(path) and files.load_checkpoint(path).get("done")):
        return _train(fields)


def _train(fields):
    """Run one training stage from TrainConfig fields; "interrupted" on SIGINT/SIGTERM
    (the stage has checkpointed, so rerunning the study resumes it)."""
    cfg = train.make_config(**fields)
    try:
        train.STAGES[cfg.stage](cfg)
    except train.Interrupted as e:
        if e.by_signal:
            return "interrupted"


def _study_cell(name, c, b, common, cell_dir):
    path = os.path.join(cell_dir, name + ".json")
    if os.path.exists(path):
        return None
    run = os.path.join(common["runs"], name)
    if _train({**common, **c, "stage": "policy", "steps": b["policy_steps"], "out": run}) == "interrupted":
        return "interrupted"
    model, _ = train.load_policy(os.path.join(run, "ckpt.pt"))
    recs = evaluate.evaluate_success({c["mode"]: model}, b["tasks"], b["episodes"], xarm_env.EVAL_SEED_OFFSET, desc=name,
                                     workers=b["workers"])
    # The held-out heading: a continuous measure of whether the policy finds its first
    # target, informative where success is 0.
    heading, blind = {}, {}
    seeds = range(xarm_env.EVAL_SEED_OFFSET, xarm_env.EVAL_SEED_OFFSET + b["heading_episodes"])
    for task in b["tasks"]:
        pol, blind[task] = heading_agreement({c["mode"]: model}, task, seeds)
        heading[task] = pol[c["mode"]]
    files.write_json(path, {"cell": c, "records": recs, "success": evaluate.aggregate(recs)[c["mode"]],
                            "heading": heading, "heading_blind": blind})


def _study_extra(out, name, fn):
    path = os.path.join(out, "cells", name + ".json")
    if not os.path.exists(path):
        files.write_json(path, fn())


def _study_intervention(names, kind, b, out):
    """Table 3 on the full-data LAWA seeds. The unperturbed success is the cell's own
    (the same policy, seeds and policy noise), so only the intervention is rolled out."""
    res = {"unperturbed": [], kind: []}
    for name in names:
        cell = files.read_json(os.path.join(out, "cells", name + ".json"))
        res["unperturbed"].append(cell["success"]["average"]["pc_success"])
        model, _ = train.load_policy(os.path.join(out, "runs", name, "ckpt.pt"))
        _, summary = evaluate.intervention_rows(model, b["tasks"], b["episodes"], xarm_env.EVAL_SEED_OFFSET, [kind],
                                                workers=b["workers"])
        res[kind].append(summary[kind])
    return res


def _study_perturb(full, b, runs):
    models = {m: train.load_policy(os.path.join(runs, name, "ckpt.pt"))[0] for m, name in full.items()}
    _, summary = evaluate.perturbation_rows(models, b["tasks"], b["perturb_episodes"], xarm_env.EVAL_SEED_OFFSET,
                                            xarm_env.PERTURBATIONS, workers=b["workers"])
    return {m: {x: v for x, v in per.items() if x != "total"} for m, per in summary.items()}


def _mean_std(values):
    return (float(np.mean(values)), float(np.std(values)) if len(values) > 1 else 0.0)


def study_results(out, cells, tables, b):
    """Tables (mean ± std over seeds, the paper beside), plots and study.json."""
    sr, per_task, heading, blind = {}, {}, {}, {}
    for name in cells:
        path = os.path.join(out, "cells", name + ".json")
        if os.path.exists(path):
            cell = files.read_json(path)
            sr[name] = cell["success"]["average"]["pc_success"]
            per_task[name] = {t: cell["success"][t]["pc_success"] for t in b["tasks"]}
            heading[name], blind = cell["heading"], cell["heading_blind"]  # blind: the same seeds in every cell
    extra = {}
    for name in ("latency", "intervention_gaussian", "intervention_shuffle", "perturb"):
        path = os.path.join(out, "cells", name + ".json")
        extra[name] = files.read_json(path) if os.path.exists(path) else None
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
    md.append("## Table 4: egocentric pre-training (paper in brackets)\n\n"
              "| mode | few-shot w/o ego | w/ ego | full w/o ego | w/ ego |\n|---|---|---|---|---|")
    for m in wam.MODES:
        paper = lambda f, e: PAPER["table1" if e else "table4_noego"][(m, f)]
        md.append(f"| {m} | " + " | ".join(f"{fmt(get(tables['table4'][(m, f, e)]))} ({paper(f, e)})"
                                         for f in (FEW_SHOT, 1.0) for e in (False, True)) + " |")
    md.append(f"\nHeld-out heading, mean over tasks{blind_note}:\n\n| mode | few-shot w/o ego | w/ ego | full w/o ego | w/ ego |"
              "\n|---|---|---|---|---|")
    for m in wam.MODES:
        md.append(f"| {m} | " + " | ".join(hfmt(hmean(tables['table4'][(m, f, e)]))
                                         for f in (FEW_SHOT, 1.0) for e in (False, True)) + " |")
    md.append("\nseed 0.\n")
    md.append("## Figure 5: fraction of egocentric video (full data)\n\n| mode | 10% | 50% | 100% | "
              "heading 10% | 50% | 100% |\n|---|---|---|---|---|---|---|")
    for m in ("fast", "lawa"):
        md.append(f"| {m} | " + " | ".join(fmt(get(tables['figure5'][(m, e)])) for e in (0.1, 0.5, 1.0)) + " | "
                  + " | ".join(hfmt(hmean(tables['figure5'][(m, e)])) for e in (0.1, 0.5, 1.0)) + " |")
    md.append(f"\nseed 0; heading: held-out, mean over tasks{blind_note}; paper: lawa 77.2 -> 80.8 (full), fast +1.0.\n")
    md.append("## Table 6: components\n\n| LA | EP | AL | few-shot | paper | full | paper | heading few-shot | full |\n"
              "|---|---|---|---|---|---|---|---|---|")
    for row, marks in (("none", ("", "", "")), ("+LA", ("x", "", "")), ("+LA+EP", ("x", "x", "")),
                       ("+LA+EP+Flow", ("x", "x", "Flow")), ("+LA+EP+Mask", ("x", "x", "Mask"))):
        p = PAPER["table6"][row]
        md.append("| " + " | ".join(marks) + f" | {fmt(get(tables['table6'][(row, FEW_SHOT)]))} | {p[0]} | "
                  f"{fmt(get(tables['table6'][(row, 1.0)]))} | {p[1]} | "
                  f"{hfmt(hmean(tables['table6'][(row, FEW_SHOT)]))} | {hfmt(hmean(tables['table6'][(row, 1.0)]))} |")
    md.append(f"\nseed 0; heading: held-out, mean over tasks{blind_note}.\n")
    if extra["latency"]:
        lat = extra["latency"]
        md.append("## Table 5: latency per action chunk (this CPU, batch 1)\n\n| mode | ms | GFLOP | paper (A800, ms) |"
                  "\n|---|---|---|---|")
        for m in wam.MODES:
            md.append(f"| {m} | {lat[m + '_ms']:.1f} | {lat[m + '_gflop']:.3f} | {PAPER['latency_ms'][m]} |")
        md.append(f"\nLAWA/Joint {lat['lawa_ms'] / lat['joint_ms']:.2f} in time, "
                  f"{lat['lawa_gflop'] / lat['joint_gflop']:.2f} in compute (paper 0.57).\n")
    for kind in ("gaussian", "shuffle"):
        r = extra[f"intervention_{kind}"]
        if r:
            md.append(f"## Table 3: latent intervention, {kind}\n\n| input | SR (%) |\n|---|---|\n"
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
        timing = files.read_json(timing_path)
        md.append(f"Total time of the study's jobs: {sum(timing.values()) / 3600:.2f} h "
                  f"(`timing.json`: seconds per job, summed over every run of the command).\n")
    text = "\n".join(md) + "\n"
    files.write_text(os.path.join(out, "study.md"), text)
    files.write_json(os.path.join(out, "study.json"), {
        "budget": b, "success": sr, "table1": {f"{m}@{f:g}": v for (m, f), v in t1.items()},
        "table1_per_task": t1_tasks, "heading": heading, "heading_blind": blind, **extra})
    _study_plots(out, t1, extra["latency"], {k: get(v) for k, v in tables["figure5"].items()})
    print(text)
    return sr


def _study_plots(out, t1, lat, fig5):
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
        pts = [(e, v) for (mm, e), v in fig5.items() if mm == m and v is not None]
        if pts:
            axes[1].plot([100 * e for e, _ in pts], [v for _, v in pts], marker="o", label=m)
    axes[1].set(xlabel="egocentric video used (%)", ylabel="success (%)", title="Figure 5")
    if lat:
        axes[2].bar(wam.MODES, [lat[m + "_ms"] for m in wam.MODES], color=["C0", "C1", "C2"])
        axes[2].set(ylabel="ms per chunk", title="Table 5 (this CPU)")
    for ax in axes[:2]:
        ax.legend(), ax.grid(alpha=0.3)
    files.save_figure(fig, os.path.join(out, "study.png"))


def main(argv=None):
    p = argparse.ArgumentParser(description="Train and evaluate every comparison of the paper.")
    p.add_argument("--budget", default="default", choices=sorted(STUDY_BUDGETS),
                   help="step and episode budgets (default: about 3 hours on 2 cores)")
    p.add_argument("--out", default="results", help="output directory (runs/, cells/, study.md, study.json)")
    p.add_argument("--data", default="data", help="data root (collected there when missing)")
    p.add_argument("--cells", default="", help="comma-separated cells of the plan to run (default: all), "
                   "e.g. lawa_data1_seed0,fast_data1_seed0")
    a = p.parse_args(argv)
    try:
        return study(a.out, a.budget, a.data, [c for c in a.cells.split(",") if c])
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
