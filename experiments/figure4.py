"""Figure 4 (Experiments, "Visualization"): the action tokens' last-layer attention over
the base camera, Fast-WAM above LAWA, on the same expert-driven states; and LAWA's
imagined intentions, its predicted latents decoded by the tokenizer's forward and mask
decoders beside the frames the policy then saw.

  python experiments/figure4.py                  # runs/eval/imagine/: attention.png, imagine_<task>.mp4/.png
"""
import argparse
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import evaluate  # noqa: E402
import experts  # noqa: E402
import files  # noqa: E402
import tokenizer as tok  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402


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
        evaluate.write_video(path, frames, fps=5)
        # The first three chunks as a still: one column per future frame, rows real /
        # imagined / mask (each frame of `frames` is those three side by side).
        cols = [np.concatenate(np.split(f, 3, axis=1), 0) for f in frames[:3 * lawa.cfg.video_frames]]
        evaluate.write_stills(path[:-4] + ".png", cols, n=len(cols))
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


def figure4(a):
    """Figure 4 (attention maps), with LAWA's imagined intentions decoded beside them."""
    models = evaluate.find_policies(a.runs, a.modes)
    written = []
    if "lawa" in models:
        tokenizer = tok.LatentActionTokenizer.from_checkpoint(models["lawa"].source["tokenizer"])
        written += imagined_intentions(models["lawa"], tokenizer, a.out, a.tasks, a.seed)
    written += attention_maps(models, a.out, a.tasks, a.seed)
    for path in written:
        print("wrote", path)
    return {"written": written}


def main(argv=None):
    p = argparse.ArgumentParser(description="Figure 4: attention maps; LAWA's imagined intentions decoded.")
    p.add_argument("--runs", default="runs", help="directory holding <mode>/ckpt.pt")
    p.add_argument("--modes", default=",".join(wam.MODES), help="comma-separated modes")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--seed", type=int, default=xarm_env.SPLIT_SEEDS["val"], help="the episode seed shown")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval/imagine)")
    a = p.parse_args(argv)
    a.modes = [m for m in a.modes.split(",") if m]
    try:
        a.tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    a.out = a.out or os.path.join(a.runs, "eval", "imagine")
    try:
        figure4(a)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
