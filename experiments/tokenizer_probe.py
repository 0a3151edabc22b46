"""How much of the robot's motion do the latent actions carry? The tokenizer's held-out
metrics and the action probe (Method, "Latent Action Tokenizer": the codes "must
retain transition information that cannot be inferred from static appearance").

  python experiments/tokenizer_probe.py --json      # about 1 min

On the held-out tenth of each video source: next-frame L1 of the forward decoder with
the true latent, with latents shuffled across the batch and of copying the previous
frame; mask IoU beside the copy-oracle (the previous frame's true mask); usage and
perplexity of the codes, how steady they are along a demo (`code_persistence`) and how
far the robot's state and motion set them (`code_predictability`). Then the action probe, the standard test of latent actions:
a ridge regression from a robot transition's hard latent to what the robot did in the
steps it spans, R^2 on held-out demos, beside two baselines through the same probe (an
untrained tokenizer, the pooled pixel difference).
"""
import argparse
import dataclasses
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import data  # noqa: E402
import files  # noqa: E402
import tokenizer as tok  # noqa: E402  (after the path: run as python experiments/tokenizer_probe.py)
import xarm_env  # noqa: E402


@torch.no_grad()
def evaluate_tokenizer(model, sampler, batches=8, batch_size=32):
    """Next-frame L1 with the true latent, with latents shuffled across the batch,
    and copying the previous frame; mask IoU, and that of copying the previous
    frame's true mask; code usage and perplexity."""
    model.eval()
    sums = {"l1_true": 0.0, "l1_shuffled": 0.0, "l1_copy": 0.0, "mask_iou": 0.0, "mask_iou_copy": 0.0}
    n, n_mask, all_idx = 0, {"mask_iou": 0, "mask_iou_copy": 0}, []
    for _ in range(batches):
        b = sampler.sample(batch_size)
        frames, masks, valid = b["frames"], b["masks"], b["valid"].flatten()
        idx, latent = model.encode(frames)
        all_idx.append(idx)
        prev, target = frames[:, :-1].flatten(0, 1)[valid], frames[:, 1:].flatten(0, 1)[valid]
        lat = latent.flatten(0, 1)[valid]
        patches = model.encoder(prev)
        pred, rtok = model.decoder(prev, patches, lat)
        perm = torch.randperm(len(lat))
        pred_s, _ = model.decoder(prev, patches, lat[perm])
        sums["l1_true"] += float((pred - target).abs().mean((1, 2, 3)).sum())
        sums["l1_shuffled"] += float((pred_s - target).abs().mean((1, 2, 3)).sum())
        sums["l1_copy"] += float((prev - target).abs().mean((1, 2, 3)).sum())
        n += len(lat)
        if isinstance(model.aux, tok.MaskDecoder) and model.aux.out_channels == 1:
            logits, _ = model.aux(rtok, lat, pred)
            t = masks[:, 1:].flatten(0, 1)[valid]
            for key, hard in (("mask_iou", logits[:, 0] > 0), ("mask_iou_copy", masks[:, :-1].flatten(0, 1)[valid])):
                u = (hard | t).sum((1, 2))
                keep = u > 0  # both empty: nothing to score
                sums[key] += float(((hard & t).sum((1, 2))[keep] / u[keep]).sum())
                n_mask[key] += int(keep.sum())
    idx = torch.cat([i.flatten() for i in all_idx])
    K = model.cfg.codebook_size
    out = {k: v / max(n, 1) for k, v in sums.items() if not k.startswith("mask_iou")}
    for k in ("mask_iou", "mask_iou_copy"):
        out[k] = sums[k] / n_mask[k] if n_mask[k] else float("nan")
    out["code_usage"] = float((torch.bincount(idx, minlength=K) > 0).float().mean())
    out["perplexity"] = tok.perplexity(idx, K)
    return out


def tokenizer_metrics(path, root="data", batches=8):
    """The metrics of the module docstring for the tokenizer checkpoint at `path`, on the
    mix it was trained on and per source; then the action probe and its baselines."""
    model = tok.LatentActionTokenizer.from_checkpoint(path)
    state = files.load_checkpoint(path)
    trained = json.loads(state.get("sources", "{}"))
    episodes = files.load_dataset(os.path.join(root, "robot"))  # read once: the val clips and the probe
    sources = data.load_sources(os.path.join(root, "robot"), os.path.join(root, "ego"), split="val",
                                 use_ego="ego" in trained, robot_episodes=episodes)
    for s in sources:  # the strides and weights the tokenizer was trained with
        if s.name in trained:
            s.stride, s.weight = trained[s.name]["stride"], trained[s.name]["weight"]
        else:
            s.weight = 1.0 / len(sources)
    sampler = data.ClipSampler(sources, model.cfg.clip_frames, seed=123)
    torch.manual_seed(0)
    res = evaluate_tokenizer(model, sampler, batches=batches)
    res["sources"] = {}
    for s in sources:  # the same metrics per source: the policy only ever sees robot clips
        torch.manual_seed(0)
        one = data.ClipSampler([dataclasses.replace(s, weight=1.0)], model.cfg.clip_frames, seed=123)
        res["sources"][s.name] = evaluate_tokenizer(model, one, batches=batches)
    torch.manual_seed(0)  # the untrained baseline: the same architecture at its initialisation
    untrained = tok.LatentActionTokenizer(model.cfg).eval()
    codes = transition_codes(model, episodes)  # the hard latents, encoded once for the probe and the code rows
    hard = {id(ep): (lat.flatten(1).numpy(), ts) for ep, _, lat, ts in codes}
    for key, feats in (("action_probe", lambda e: hard.get(id(e)) or probe_features(model, e)),
                       ("action_probe_continuous", lambda e: probe_features(model, e, hard=False)),
                       ("action_probe_untrained", lambda e: probe_features(untrained, e)),
                       ("action_probe_pixels", lambda e: pixel_difference_features(e, model.cfg.robot_stride))):
        probe = action_probe(episodes, feats, model.cfg.robot_stride)
        res[key + "_r2"], res[key + "_r2_xyz"] = probe["r2"], probe["r2_xyz"]
        res[key + "_gripper_acc"] = probe["gripper_acc"]
    res["action_probe_gripper_majority"] = probe["gripper_majority"]
    if codes:
        res.update(code_persistence(codes))
        res.update(code_predictability(codes, model.cfg.robot_stride, model.cfg.codebook_size))
    return res


@torch.no_grad()
def transition_codes(tokenizer, episodes):
    """Per demo: the code indices (n, L) and embeddings (n, L, d_q) of each probed
    transition's latent, and its t (demos shorter than one transition left out)."""
    out = []
    for ep in episodes:
        clips, ts = probe_clips(ep, tokenizer.cfg.robot_stride, tokenizer.cfg.clip_frames)
        if len(ts):
            idx, lat = tokenizer.encode(clips)
            out.append((ep, idx[:, 0], lat[:, 0], ts))
    return out


def code_persistence(codes):
    """How steady the codes are along a demo: the share of latent tokens whose code is the
    same as in the next probed transition (the motion that follows), beside the same share
    between random pairs of transitions at the same token position (chance); and the mean
    cosine of the two codebook embeddings, beside its chance. Codes that flip between
    neighbouring transitions of one smooth motion are targets o_t hardly determines."""
    same = torch.cat([(i[1:] == i[:-1]).float().flatten() for _, i, _, _ in codes])
    cos = torch.cat([F.cosine_similarity(l[1:], l[:-1], dim=-1).flatten() for _, _, l, _ in codes])
    idx, lat = torch.cat([c[1] for c in codes]), torch.cat([c[2] for c in codes])
    perm = torch.randperm(len(idx), generator=torch.Generator().manual_seed(0))     # mostly other demos
    return {"code_persistence": float(same.mean()), "code_persistence_chance": float((idx[perm] == idx).float().mean()),
            "code_cosine_next": float(cos.mean()),
            "code_cosine_chance": float(F.cosine_similarity(lat[perm], lat, dim=-1).mean())}


def code_predictability(codes, stride, num_codes, steps=1500, fit_fraction=0.8, seed=0):
    """How far the codes are set by what the robot was and did: held-out accuracy (demos
    split as the action probe splits them) of a small MLP classifying each latent token's
    code from the robot's state at t (`code_from_state_acc`: part of what o_t shows; a
    latent expert that reads o_t can do as well) and from the state plus the motion
    executed over the transition (`code_from_motion_acc`), beside each token position's
    most common code (`code_majority_acc`). `code_from_state_sampled`: the mean probability
    the state-only MLP gives the true code, i.e. how often a code drawn from its predicted
    distribution is the true one (what a latent expert sampling its imagination can expect)."""
    by_task = {}
    for c in codes:
        by_task.setdefault(str(c[0]["task"][0]), []).append(c)
    xs, ys, test = [], [], []
    for cs in by_task.values():
        n_fit = max(1, min(len(cs) - 1, int(round(fit_fraction * len(cs)))))
        for i, (ep, idx, _, ts) in enumerate(cs):
            state = ep["observation.state"]
            moved = state[:, xarm_env.STATE_COMMAND_POSE][ts + stride] - state[:, xarm_env.STATE_COMMAND_POSE][ts]
            moved[:, 3] = (moved[:, 3] + np.pi) % (2 * np.pi) - np.pi
            grip = state[:, xarm_env.STATE_GRIPPER_COMMAND]
            xs.append(np.concatenate([state[ts], moved / PROBE_ACTION_SCALE, (grip[ts + stride] - grip[ts])[:, None]], 1))
            ys.append(idx)
            test.append(np.full(len(ts), i >= n_fit))
    x, y, test = np.concatenate(xs).astype(np.float32), torch.cat(ys).long(), torch.as_tensor(np.concatenate(test))
    x = torch.as_tensor((x - x[~test.numpy()].mean(0)) / (x[~test.numpy()].std(0) + 1e-6))
    K, L, n_state = num_codes, y.shape[1], codes[0][0]["observation.state"].shape[1]
    res = {}
    for key, cols in (("code_from_state_acc", slice(0, n_state)), ("code_from_motion_acc", slice(None))):
        torch.manual_seed(seed)
        xf = x[:, cols]
        net = torch.nn.Sequential(torch.nn.Linear(xf.shape[1], 256), torch.nn.GELU(), torch.nn.Linear(256, 256),
                                  torch.nn.GELU(), torch.nn.Linear(256, L * K))
        opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
        fit = torch.nonzero(~test).flatten()
        for _ in range(steps):
            b = fit[torch.randint(len(fit), (512,))]
            loss = F.cross_entropy(net(xf[b]).view(-1, K), y[b].flatten())
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            logits = net(xf[test]).view(-1, L, K)
            res[key] = float((logits.argmax(-1) == y[test]).float().mean())
            if key == "code_from_state_acc":
                p = logits.softmax(-1).gather(-1, y[test][..., None])
                res["code_from_state_sampled"] = float(p.mean())
    majority = torch.stack([torch.bincount(y[~test][:, j], minlength=K).argmax() for j in range(L)])
    res["code_majority_acc"] = float((y[test] == majority).float().mean())
    return res


# The action probe (the standard test of latent actions): does the latent of a robot
# transition o_t -> o_{t+s} say what the robot did in those s steps? A ridge regression
# from the transition's features to the summed actions, fit on the first 80% of each
# task's demos and scored (R^2) on the rest.
PROBE_EVERY = 2  # a transition starting at every 2nd control step (neighbours are near-duplicates)


def probe_clips(ep, stride, frames_per_clip):
    """The clips o_t, o_{t+s}, ... of an episode for every probed t (those the policy's
    latent targets are made of), and those t: only transitions inside the episode."""
    T = len(ep["action"])
    ts = np.arange(0, T - stride, PROBE_EVERY)
    idx = data.clip_index(ts, stride, frames_per_clip, T)
    frames = tok.frames_to_float(ep["observation.images.base"])
    return frames[torch.as_tensor(idx)], ts                                            # (n, F, 3, H, W)


@torch.no_grad()
def probe_features(tokenizer, ep, hard=True):
    """The hard latent of each probed transition (its first in the clip), L x d_q flattened;
    hard=False: the compressed h_k before its nearest code replaces it (what quantisation keeps)."""
    clips, ts = probe_clips(ep, tokenizer.cfg.robot_stride, tokenizer.cfg.clip_frames)
    h = tokenizer.encode(clips)[1] if hard else tokenizer.nsvq.project(tokenizer.transitions(clips))
    return h[:, 0].flatten(1).numpy(), ts                                              # (n, L * d_q)


def pixel_difference_features(ep, stride, pool=4):
    """Baseline: the 4x-pooled pixel difference o_{t+s} - o_t (16 x 16 x 3 at 64x64)."""
    clips, ts = probe_clips(ep, stride, 2)
    diff = torch.nn.functional.avg_pool2d(clips[:, 1] - clips[:, 0], pool)
    return diff.flatten(1).numpy(), ts


PROBE_ACTION_SCALE = np.array([xarm_env.MAX_DPOS] * 3 + [xarm_env.MAX_DYAW], np.float32)  # m, m, m, rad per unit action


RIDGES = (1.0, 10.0, 100.0, 1000.0, 10000.0)  # the probe's penalty is chosen among these


def action_probe(episodes, features, stride, ridge=None, fit_fraction=0.8):
    """R^2 on held-out demos of a ridge regression from features(ep) -> (n, d) to the executed
    dx, dy, dz, dyaw summed over the s steps of each transition (r2: mean over dx, dy, dz), and
    the accuracy of the gripper's change (closes / opens / neither) from the same features.
    ridge=None: the penalty in RIDGES that scores best on the last fifth of the fitting demos
    (the held-out demos never choose it), then refit on all of them. A fixed 1 let the pixel
    difference's near-constant background pixels blow up on held-out demos (R^2 -1.9 on v4)."""
    by_task = {}
    for ep in episodes:
        by_task.setdefault(str(ep["task"][0]), []).append(ep)
    split = {"fit": ([], [], []), "test": ([], [], [])}
    inner = []  # per fitting row: is its demo among the last fifth of the fitting demos (chooses the penalty)
    for eps in by_task.values():
        n_fit = max(1, min(len(eps) - 1, int(round(fit_fraction * len(eps)))))  # >= 1 held out where 2 exist
        n_inner = max(1, int(round(fit_fraction * n_fit)))
        for i, ep in enumerate(eps):
            x, ts = features(ep)
            if len(ts) == 0:  # shorter than one transition
                continue
            # What the robot did: the change of the commanded pose in action units, i.e. the
            # sum of the executed actions. Not the recorded labels: a demo executes them
            # with noise, and a fumble executes something else entirely.
            pose = ep["observation.state"][:, xarm_env.STATE_COMMAND_POSE]
            moved = pose[ts + stride] - pose[ts]                                         # (n, 4)
            moved[:, 3] = (moved[:, 3] + np.pi) % (2 * np.pi) - np.pi                   # yaw across +-pi
            moved = moved / PROBE_ACTION_SCALE
            grip = ep["observation.state"][:, xarm_env.STATE_GRIPPER_COMMAND]
            change = np.sign(np.round(grip[ts + stride] - grip[ts], 3)).astype(int) + 1  # 0 opens, 1 no, 2 closes
            for store, v in zip(split["fit" if i < n_fit else "test"], (x, moved, change)):
                store.append(v)
            if i < n_fit:
                inner.append(np.full(len(ts), i >= n_inner))
    if not split["fit"][0] or not split["test"][0]:
        raise ValueError("the action probe needs at least two demos of a task, one to fit and one to score")
    (xf, yf, cf), (xt, yt, ct) = [[np.concatenate(v) for v in split[k]] for k in ("fit", "test")]
    mu, sd = xf.mean(0), xf.std(0) + 1e-6
    xf, xt = (xf - mu) / sd, (xt - mu) / sd
    xf, xt = [np.concatenate([x, np.ones((len(x), 1))], 1) for x in (xf, xt)]
    targets = np.concatenate([yf, np.eye(3)[cf]], 1)                                   # (n, 4 + 3)

    def solve(x, y, lam):
        return np.linalg.solve(x.T @ x + lam * np.eye(x.shape[1]), x.T @ y)

    chose = ridge
    if chose is None:
        val = np.concatenate(inner)
        if val.all() or not val.any():  # too few demos to hold some back: the smallest penalty
            chose = RIDGES[0]
        else:
            def val_error(lam):
                return float((((xf[val] @ solve(xf[~val], targets[~val], lam))[:, :4] - yf[val]) ** 2).mean())
            chose = min(RIDGES, key=val_error)
    w = solve(xf, targets, chose)
    pred = xt @ w
    r2 = 1 - ((pred[:, :4] - yt) ** 2).sum(0) / ((yt - yt.mean(0)) ** 2).sum(0)
    return {"r2": float(r2[:3].mean()), "r2_xyz": [round(float(v), 4) for v in r2[:3]], "r2_yaw": float(r2[3]),
            "gripper_acc": float((pred[:, 4:].argmax(1) == ct).mean()),
            "gripper_majority": float(np.bincount(ct, minlength=3).max() / len(ct)), "ridge": float(chose)}


def tokenizer_table(ckpt, root, out):
    """Print the metrics of `ckpt` on the held-out clips under `root` as tables; write
    <out>/tokenizer_metrics.json."""
    res = tokenizer_metrics(ckpt, root)
    keys = [k for k in res if k != "sources" and not k.startswith(("action_probe", "code_"))]
    print("| clips | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys))
    for name, r in [("all (training mix)", res)] + list(res["sources"].items()):
        print(f"| {name} | " + " | ".join(f"{r[k]:.4f}" for k in keys) + " |")
    print("\n| action probe (held-out demos) | R^2 (dx, dy, dz mean) | dx, dy, dz | gripper change acc |"
          "\n|---|---|---|---|")
    for key, name in (("action_probe", "the tokenizer's latent"), ("action_probe_continuous", "h before quantisation"),
                      ("action_probe_untrained", "untrained tokenizer"),
                      ("action_probe_pixels", "pooled pixel difference")):
        print(f"| {name} | {res[key + '_r2']:.3f} | {', '.join(f'{v:.2f}' for v in res[key + '_r2_xyz'])} | "
              f"{res[key + '_gripper_acc']:.3f} |")
    print(f"(gripper: always guessing the most common change scores {res['action_probe_gripper_majority']:.3f})")
    if "code_persistence" in res:
        print(f"\ncodes along a demo: the next transition's code is the same for {res['code_persistence']:.3f} "
              f"of the tokens (another demo's, chance: {res['code_persistence_chance']:.3f}); cosine of the "
              f"two embeddings {res['code_cosine_next']:.3f} (chance {res['code_cosine_chance']:.3f})")
        print(f"a code from the robot's state: {res['code_from_state_acc']:.3f} held out (drawn from the "
              f"predicted distribution: {res['code_from_state_sampled']:.3f}); from the state and the "
              f"motion done: {res['code_from_motion_acc']:.3f}; each position's most common code: "
              f"{res['code_majority_acc']:.3f}")
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "tokenizer_metrics.json"), res)
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description="Held-out tokenizer metrics and the action probe.")
    p.add_argument("--runs", default="runs", help="directory holding runs/tokenizer/ckpt.pt")
    p.add_argument("--tokenizer-ckpt", default="", help="tokenizer checkpoint (default <runs>/tokenizer/ckpt.pt)")
    p.add_argument("--data", default="data", help="data root (<data>/robot, <data>/ego)")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    try:
        res = tokenizer_table(a.tokenizer_ckpt or os.path.join(a.runs, "tokenizer", "ckpt.pt"), a.data, out)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
