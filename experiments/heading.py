"""Does a policy find its first target from pixels? The first chunk's heading against
the expert's, without rollouts (a diagnostic beside Table 1: a policy can fail an
episode late, but one that heads the wrong way from the start did not localise).

  python experiments/heading.py --episodes 20

From the same reset, the cosine between the horizontal end-effector displacement of a
policy's first chunk and that of the expert's first H actions, on held-out and
training seeds, beside `blind`: the expert's mean displacement over those seeds, one
heading for every scene, about the best a policy that ignores its images can do.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import evaluate  # noqa: E402  (after the path: run as python experiments/heading.py)
import experts  # noqa: E402
import files  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402


def heading_agreement(models, task, seeds):
    """({mode: mean cosine}, blind) over `seeds` of `task`. The vertical part of the
    displacement is left out: it is the same in every episode."""
    env = xarm_env.make_env(task)
    H = next(iter(models.values())).cfg.horizon
    cos = lambda u, v: float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v) + 1e-9))
    d_expert, scores = [], {m: [] for m in models}
    for s in seeds:
        env.reset(seed=s)
        expert, d = experts.Expert(env), np.zeros(2)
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


def heading_table(models, tasks, episodes, seed, out):
    """Every mode's heading on `episodes` held-out seeds from `seed` and as many training
    seeds from 0, printed as a table; written to <out>/heading.json."""
    res = {m: {} for m in list(models) + ["blind"]}
    for split, s0 in (("held_out", seed), ("training", 0)):
        for m in res:
            res[m][split] = {}
        for t in tasks:
            pol, blind = heading_agreement(models, t, range(s0, s0 + episodes))
            for m, v in {**pol, "blind": blind}.items():
                res[m][split][t] = v
    print("| policy | seeds | " + " | ".join(tasks) + " |\n|---|---|" + "---|" * len(tasks))
    for m, r in res.items():
        for split, per in r.items():
            print(f"| {m} | {split} | " + " | ".join(f"{per[t]:.2f}" for t in tasks) + " |")
    files.write_json(os.path.join(out, "heading.json"), res)
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description="First-chunk heading agreement with the expert.")
    p.add_argument("--runs", default="runs", help="directory holding runs/<mode>/ckpt.pt")
    p.add_argument("--modes", default=",".join(wam.MODES), help="comma-separated modes")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--episodes", type=int, default=20, help="held-out seeds (and as many training seeds) per task")
    p.add_argument("--seed", type=int, default=xarm_env.EVAL_SEED_OFFSET, help="first held-out seed")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    try:
        tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    try:
        models = evaluate.find_policies(a.runs, [m for m in a.modes.split(",") if m])
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    res = heading_table(models, tasks, a.episodes, a.seed, out)
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
