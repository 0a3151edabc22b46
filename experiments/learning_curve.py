"""Success against passes over the demos: policies of one mode trained for more or fewer
samples from the same pre-trained parts, evaluated on the same validation episodes.
Each point is a runs directory holding <mode>/config.json (its steps and batch) and
eval/eval_info.json (`python evaluate.py --runs DIR --modes M --split val`), or else an
eval/intervention_*_info.json, whose unperturbed rows are the same episodes. Prints the
table (per task, Wilson intervals) and each point against the first, paired on the same
episodes; writes the plot.

  python experiments/learning_curve.py --mode lawa runs/c_new_1x runs/c_new_2x runs/c_new_4x \
      --plot results/figures/learning_curve_lawa.png
"""
import argparse
import glob
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import files  # noqa: E402
import stats  # noqa: E402


def point(runs, mode):
    """One curve point: passes over the demos, per-episode records."""
    cfg_path, info_path = os.path.join(runs, mode, "config.json"), os.path.join(runs, "eval", "eval_info.json")
    infos = [p for p in [info_path] + sorted(glob.glob(os.path.join(runs, "eval", "intervention_*_info.json")))
             if os.path.exists(p)]
    for p, found in ((cfg_path, os.path.exists(cfg_path)), (info_path, bool(infos))):
        if not found:
            raise FileNotFoundError(f"{p} is missing: train and evaluate {runs} first")
    cfg = files.read_json(cfg_path)
    train = cfg["train"]
    n = cfg.get("demo_frames")
    if not n:
        raise ValueError(f"{cfg_path} records no demo_frames (written by train.py's policy stage): train it again")
    recs = [r for r in files.read_json(infos[0])["per_episode"] if r["mode"] == mode and r["perturbation"] == "none"
            and r.get("intervention", "unperturbed") == "unperturbed"]
    if not recs:
        raise ValueError(f"{infos[0]} holds no unperturbed {mode} episodes")
    return {"runs": runs, "steps": train["steps"], "passes": train["steps"] * train["batch_size"] / n, "records": recs}


def plot(points, tasks, path, mode):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    x = [p["passes"] for p in points]
    for task in tasks + ["average"]:
        y = [100 * np.mean([r["success"] for r in p["records"] if task == "average" or r["task"] == task])
             for p in points]
        ax.plot(x, y, "o-", lw=2.5 if task == "average" else 1.2, label=task)
    ax.set_xscale("log", base=2)
    ax.set_xticks(x, [f"{v:.1f}" for v in x])
    ax.set_xlabel("passes over the demos (policy samples / demo frames)")
    ax.set_ylabel("success (%), validation episodes")
    ax.set_ylim(0, 100)
    ax.set_title(f"{mode}: success against training passes")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    files.save_figure(fig, path)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="runs directories, one per point, fewest passes first")
    p.add_argument("--mode", default="lawa")
    p.add_argument("--plot", default="", help="PNG path for the curve")
    a = p.parse_args(argv)
    try:
        points = [point(r, a.mode) for r in a.runs]
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    tasks = list(dict.fromkeys(r["task"] for r in points[0]["records"]))
    print("| runs | steps | passes | " + " | ".join(tasks) + " | average | vs first (paired) |")
    print("|---|---|---|" + "---|" * (len(tasks) + 2))
    for pt in points:
        rates = [100 * np.mean([r["success"] for r in pt["records"] if r["task"] == t]) for t in tasks]
        avg = [r["success"] for r in pt["records"]]
        lo, hi = (100 * v for v in stats.wilson_interval(sum(avg), len(avg)))
        d = stats.paired_difference(pt["records"], points[0]["records"])["average"]
        vs = "" if pt is points[0] else f"{d['diff']:+.1f} [{d['ci95'][0]:+.1f}, {d['ci95'][1]:+.1f}], p = {d['mcnemar_p']:.3g}"
        print(f"| {pt['runs']} | {pt['steps']} | {pt['passes']:.1f} | " + " | ".join(f"{v:.0f}" for v in rates)
              + f" | {100 * np.mean(avg):.1f} [{lo:.1f}, {hi:.1f}] | {vs} |")
    if a.plot:
        plot(points, tasks, a.plot, a.mode)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
