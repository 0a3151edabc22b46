"""Which latent targets can a policy foresee? (issue: a foreseeable intention; Method,
"Latent Action as Intention": the latent expert denoises in the codes' continuous space.)

  python experiments/target_kinds.py                 # about 2 minutes: repeatability and the probe

For each kind of latent target the tokenizer can give (tokenizer.encode's kinds: "code",
the codebook embeddings the paper trains on; "h", the projected h_k before quantisation):

  repeatability  the expert from one start state twice, its DART noise (sigma 0.1, the
                 demos') redrawn: how alike the two clips' targets are at each of the
                 first clip's transitions: the share of tokens with the same code (code),
                 the mean cosine (h); chance: the same between two different start states;
                 and how often a clip's redraw is, of every start state's redraw, the most
                 alike to it (a scale-free score both kinds share; chance 1 / states).
  probe          how much of the robot's next motion a ridge regression reads from the
                 target (R^2 of dx, dy, dz on held-out demos; experiments/tokenizer_probe.py).

How well a trained latent expert foresees each kind, imagined against true and against
another sample's (chance), is experiments/latent_use.py's cos_imagined / cos_shuffled.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import experts  # noqa: E402
import files  # noqa: E402
import tokenizer as tok  # noqa: E402  (after the path: run as python experiments/target_kinds.py)
import xarm_env  # noqa: E402
from experiments import tokenizer_probe  # noqa: E402

KINDS = ("code", "h")
SEED0 = xarm_env.SPLIT_SEEDS["val"] + 50_000  # validation layouts no evaluation reads


def first_clip(env, seed, draw, steps, noise=0.1):
    """Base-camera frames 0..steps of the expert from seed's layout, its executed noise drawn
    from (seed, draw): (steps + 1, H, W, 3) uint8. The labels are noise-free; the frames
    are what the tokenizer sees."""
    obs, _ = env.reset(seed=seed)
    expert = experts.Expert(env, noise=noise, rng=np.random.default_rng([seed, draw]))
    frames = [obs["base"]]
    for _ in range(steps):
        obs, *_ = env.step(expert.executed(expert.act()))
        frames.append(obs["base"])
    return np.stack(frames)


@torch.no_grad()
def repeatability(tokenizer, tasks, seeds, noise=0.1):
    """{task: {kind: {"same", "chance", "retrieval": [per transition]}}}: the first clip's
    targets under two noise draws from one start state, and between two start states."""
    s, T = tokenizer.cfg.robot_stride, tokenizer.cfg.clip_frames
    out = {}
    for task in tasks:
        env = xarm_env.make_env(task, masks=False)
        clips = {d: [] for d in (0, 1)}
        for seed in seeds:
            for d in (0, 1):
                clips[d].append(first_clip(env, seed, d, s * (T - 1), noise)[::s])      # (T, H, W, 3)
        env.close()
        a, b = (tok.frames_to_float(np.stack(clips[d])) for d in (0, 1))               # (n, T, 3, H, W)
        other = b.roll(1, 0)                                                            # another start state's
        res = {}
        for kind in KINDS:
            (ia, la), (ib, lb), (io, lo) = (tokenizer.encode(x, kind) for x in (a, b, other))
            if kind == "code":
                sim = lambda x, y: (x[:, None] == y[None]).float().mean(-1)            # (n, n, T-1)
                x, y, z = ia, ib, io
            else:
                sim = lambda x, y: torch.nn.functional.cosine_similarity(x[:, None], y[None], dim=-1).mean(-1)
                x, y, z = la, lb, lo
            pairs = sim(x, y)                                                           # (n, n, T-1): draw 0 x draw 1
            same = pairs.diagonal(dim1=0, dim2=1).mean(-1)                              # (T-1,)
            chance = torch.stack([sim(x[i:i + 1], z[i:i + 1])[0, 0] for i in range(len(x))]).mean(0)
            found = (pairs.argmax(1) == torch.arange(len(x))[:, None]).float().mean(0)  # own redraw the nearest
            res[kind] = {"same": same.tolist(), "chance": chance.tolist(), "retrieval": found.tolist()}
        out[task] = res
    return out


def probe(tokenizer, data_dir, per_task):
    """{kind: the action probe's R^2 (dx, dy, dz)} on the first `per_task` demos of each task."""
    robot = files.load_dataset(os.path.join(data_dir, "robot"))
    by_task = {}
    for ep in robot:
        by_task.setdefault(str(ep["task"][0]), []).append(ep)
    eps = [ep for v in by_task.values() for ep in v[:per_task]]
    s = tokenizer.cfg.robot_stride
    return {kind: tokenizer_probe.action_probe(
        eps, lambda ep, hard=(kind == "code"): tokenizer_probe.probe_features(tokenizer, ep, hard), s)["r2"]
        for kind in KINDS}


def markdown(rep, r2):
    lines = ["| task | kind | same start, noise redrawn (transitions 1-4) | another start (chance) | "
             "its redraw the nearest |", "|---|---|---|---|---|"]
    f = lambda xs: " / ".join(f"{x:.2f}" for x in xs)
    for task, by_kind in rep.items():
        for kind, v in by_kind.items():
            lines.append(f"| {task} | {kind} | {f(v['same'])} | {f(v['chance'])} | {f(v['retrieval'])} |")
    lines += ["", "code: share of tokens with the same code; h: mean cosine over tokens. Nearest: the share of "
              "start states whose redrawn clip's target is, of all start states' redrawn targets, the most "
              "alike to its own (chance 1 / start states).", "",
              "| kind | action probe R^2 (dx, dy, dz; held-out demos) |", "|---|---|"]
    lines += [f"| {k} | {v:.3f} |" for k, v in r2.items()]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description="Repeatability and action probe of each latent target kind.")
    p.add_argument("--runs", default="runs", help="directory holding tokenizer/ckpt.pt")
    p.add_argument("--tokenizer-ckpt", default="", help="the tokenizer (default <runs>/tokenizer/ckpt.pt)")
    p.add_argument("--data", default="data", help="data root holding robot/ (the probe's demos)")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--seeds", type=int, default=30, help="start states per task")
    p.add_argument("--probe-demos", type=int, default=40, help="demos per task for the probe (0: no probe)")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    try:
        tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    if a.seeds < 2 or a.probe_demos < 0 or a.probe_demos == 1:
        p.error(f"--seeds must be >= 2 and --probe-demos 0 or >= 2, got {a.seeds} and {a.probe_demos}")
    try:
        tokenizer = tok.LatentActionTokenizer.from_checkpoint(a.tokenizer_ckpt or os.path.join(a.runs, "tokenizer",
                                                                                                "ckpt.pt"))
        rep = repeatability(tokenizer, tasks, range(SEED0, SEED0 + a.seeds))
        r2 = probe(tokenizer, a.data, a.probe_demos) if a.probe_demos else {}
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    res = {"repeatability": rep, "probe_r2": r2}
    files.write_json(os.path.join(out, "target_kinds.json"), res)
    files.write_text(os.path.join(out, "target_kinds.md"), markdown(rep, r2))
    print(markdown(rep, r2))
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
