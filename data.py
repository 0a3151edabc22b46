"""The training data (Method, "Action-free Egocentric Pre-training", "Training
Objective"): the frames and actions train.py reads, in two kinds.

Clips of action-free video, for the tokenizer and the experts' pre-training: robot
demos, egocentric clips and folders of real video become clips of H+1 frames with a
per-source frame stride (motion-speed alignment: one transition covers about as much
motion in every source) and weighted source sampling (rebalancing: robot clips a set
share of the samples; the paper ~20%).

Policy samples from the demos: (o_t, c, s_t, z_{t+1:t+H}, l_{t+1:t+H}, a_{t+1:t+H}),
the latent targets l made once by the frozen tokenizer.
"""
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

import egocentric
import files
import tokenizer as tok


@dataclass
class Source:
    """Episodes of one video source: frames uint8 (T,H,W,3), masks bool (T,H,W) or None."""
    name: str
    episodes: list
    masks: list
    stride: int = 1
    motion: float = float("nan")
    weight: float = 0.0
    is_robot: bool = False


def motion_speed(episodes, masks, pairs=64, seed=0):
    """Median per-frame motion (mean Farneback flow magnitude in pixels), over the
    manipulator/hand mask where masks exist, over the whole frame otherwise."""
    import cv2
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(pairs):
        e = int(rng.integers(len(episodes)))
        frames = episodes[e]
        if len(frames) < 2:
            continue
        k = int(rng.integers(1, len(frames)))
        mag = np.linalg.norm(tok.dense_flow(frames[k - 1], frames[k]), axis=-1)
        region = None
        if masks is not None and masks[e] is not None:
            region = masks[e][k - 1] | masks[e][k]
            region = cv2.dilate(region.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        vals.append(float(mag[region].mean()) if region is not None and region.any() else float(mag.mean()))
    if not vals:
        raise ValueError("cannot measure motion speed: no episode has 2 or more frames")
    return float(np.median(vals))


def align_and_weight(sources, robot_stride=2, robot_share=0.2):
    """Speed alignment: stride_s = round(robot_stride * motion_robot / motion_s), so one
    transition covers about as much motion in every source. Rebalancing: robot sources
    get `robot_share` of the expected samples, the rest split by their clip counts."""
    if not sources:
        raise ValueError("no video sources to train the tokenizer on")
    robot = [s for s in sources if s.is_robot]
    for s in sources:
        if np.isnan(s.motion):
            s.motion = motion_speed(s.episodes, s.masks)
    ref = np.mean([s.motion for s in robot]) if robot else None
    for s in sources:
        s.stride = robot_stride if (s.is_robot or ref is None) else max(1, int(round(robot_stride * ref / s.motion)))
    others = [s for s in sources if not s.is_robot]
    share = robot_share if (robot and others) else (1.0 if robot else 0.0)
    n_robot = sum(len(s.episodes) for s in robot)
    n_other = sum(len(s.episodes) for s in others)
    for s in robot:
        s.weight = share * len(s.episodes) / n_robot
    for s in others:
        s.weight = (1 - share) * len(s.episodes) / n_other
    return sources


class ClipSampler:
    """Samples clips of `clip_frames` frames at each source's stride; clips past an
    episode's end are padded with its last frame and their transitions marked invalid.
    With `flip`, half the clips are mirrored left-right, frames and masks together."""

    def __init__(self, sources, clip_frames, seed=0, flip=False):
        self.sources, self.T, self.flip = sources, clip_frames, flip
        self.rng = np.random.default_rng(seed)
        w = np.array([s.weight for s in sources], dtype=np.float64)
        if w.sum() <= 0:
            raise ValueError("source weights sum to zero")
        self.p = w / w.sum()

    def sample(self, batch):
        frames, masks, valid, src = [], [], [], []
        for _ in range(batch):
            si = int(self.rng.choice(len(self.sources), p=self.p))
            f, m, v = self.clip(si, *self._random_start(si))
            if self.flip and self.rng.random() < 0.5:  # a mirrored clip is as plausible a clip
                f, m = f[:, :, ::-1], m[:, :, ::-1]
            frames.append(f), masks.append(m), valid.append(v), src.append(si)
        return self._to_torch(frames, masks, valid, src)

    def _random_start(self, si):
        s = self.sources[si]
        lengths = np.array([len(e) for e in s.episodes], dtype=np.float64)
        e = int(self.rng.choice(len(lengths), p=lengths / lengths.sum()))
        return e, int(self.rng.integers(len(s.episodes[e])))

    def clip(self, si, e, start):
        s = self.sources[si]
        ep, mk = s.episodes[e], s.masks[e] if s.masks is not None else None
        idx = start + s.stride * np.arange(self.T)
        real = idx < len(ep)
        idx = np.minimum(idx, len(ep) - 1)
        H, W = ep.shape[1:3]
        m = mk[idx] if mk is not None else np.zeros((self.T, H, W), bool)
        return ep[idx], m, real[1:]

    @staticmethod
    def _to_torch(frames, masks, valid, src):
        f = tok.frames_to_float(np.stack(frames))                                 # (B, T, 3, H, W)
        return {"frames": f, "masks": torch.from_numpy(np.stack(masks)), "valid": torch.from_numpy(np.stack(valid)),
                "source": torch.tensor(src)}


def load_sources(robot_dir="data/robot", ego_dir="data/ego", video_dirs=(), split="train", val_fraction=0.1,
                 ego_fraction=1.0, use_ego=True, camera="base", robot_episodes=None):
    """Robot base-camera video (with manipulator masks), egocentric clips (hand masks)
    and real-video folders as sources; the last `val_fraction` of each is held out.
    `robot_episodes`: the robot demos already loaded from robot_dir (read once)."""
    sources = []

    def split_eps(items):
        n_val = max(1, int(round(len(items) * val_fraction))) if len(items) > 1 else 0
        return items[:len(items) - n_val] if split == "train" else items[len(items) - n_val:]

    robot = split_eps(robot_episodes if robot_episodes is not None else files.load_dataset(robot_dir))
    sources.append(Source("robot", [e[f"observation.images.{camera}"] for e in robot],
                              [e[f"observation.masks.{camera}"] for e in robot], is_robot=True))
    if use_ego and ego_dir and ego_fraction > 0:
        ego = split_eps(files.load_dataset(ego_dir))
        ego = ego[:max(1, int(round(len(ego) * ego_fraction)))]
        sources.append(Source("ego", [e["observation.images.ego"] for e in ego],
                                  [e["observation.masks.ego"] for e in ego]))
    for d in video_dirs:
        vids = split_eps(egocentric.load_video_folder(d))
        masks = [m for _, m in vids]
        sources.append(Source(os.path.basename(os.path.normpath(d)), [f for f, _ in vids],
                                  masks if all(m is not None for m in masks) else None))
    return [s for s in sources if s.episodes]


def clip_batch(sampler, rng, bs, device):
    """Action-free clips for the pre-training stages: frames (B, F+1, 3, H, W), their
    transitions' validity (B, F), and empty instructions (B, 1)."""
    sampler.rng = rng
    b = sampler.sample(bs)
    return b["frames"].to(device), b["valid"].to(device), torch.zeros(bs, 1, dtype=torch.long, device=device)


class PolicyData:
    """Demos in memory with per-step samples (o_t, c, s_t, z_{t+1:t+H}, l_{t+1:t+H}, a_{t+1:t+H})."""

    def __init__(self, episodes, wcfg, latents=None):
        self.eps, self.cfg, self.latents = episodes, wcfg, latents
        self.index = np.array([(e, t) for e, ep in enumerate(episodes) for t in range(len(ep["action"]))])

    def sample(self, rng, batch, augment=0):
        cfg = self.cfg
        H, s = cfg.horizon, cfg.video_stride
        picks = self.index[rng.integers(len(self.index), size=batch)]
        out = {k: [] for k in ("base", "wrist", "state", "future", "future_valid", "action", "action_valid",
                               "latent", "latent_valid", "instruction")}
        for e, t in picks:
            ep = self.eps[e]
            T = len(ep["action"])
            fut = t + s * np.arange(1, cfg.video_frames + 1)
            out["base"].append(ep["observation.images.base"][t])
            out["wrist"].append(ep["observation.images.wrist"][t])
            out["state"].append(ep["observation.state"][t])
            out["future"].append(ep["observation.images.base"][np.minimum(fut, T - 1)])
            out["future_valid"].append(fut <= T - 1)
            a = np.arange(t, t + H)
            out["action"].append(ep["action"][np.minimum(a, T - 1)])
            out["action_valid"].append(a <= T - 1)
            if self.latents is not None:
                out["latent"].append(self.latents[e][t])
                out["latent_valid"].append(fut <= T - 1)
            out["instruction"].append(str(ep["language_instruction"][0]))
        to = lambda x, dt=torch.float32: torch.as_tensor(np.stack(x), dtype=dt)
        base, wrist, future = (tok.frames_to_float(np.stack(out[k])) for k in ("base", "wrist", "future"))
        if augment:  # the same random shift for o_t and its future frames; its own for the wrist
            base, future = random_shift(torch.cat([base[:, None], future], 1), augment, rng).split([1, cfg.video_frames], 1)
            base = base[:, 0]
            wrist = random_shift(wrist[:, None], augment, rng)[:, 0]
        batch = {"base": base, "wrist": wrist, "state": to(out["state"]), "future": future,
                 "future_valid": to(out["future_valid"], torch.bool), "action": to(out["action"]),
                 "action_valid": to(out["action_valid"], torch.bool), "instruction": out["instruction"]}
        if self.latents is not None:
            batch["latent"] = to(out["latent"])
            batch["latent_valid"] = to(out["latent_valid"], torch.bool)
        return batch


def random_shift(x, pad, rng):
    """x (B, T, 3, H, W): pad by replication, crop back at a random offset per sample."""
    B, T, C, H, W = x.shape
    p = F.pad(x.flatten(1, 2), (pad,) * 4, mode="replicate").view(B, T, C, H + 2 * pad, W + 2 * pad)
    off = rng.integers(0, 2 * pad + 1, size=(B, 2))
    return torch.stack([p[i, :, :, oy:oy + H, ox:ox + W] for i, (oy, ox) in enumerate(off)])


def select_demos(episodes, fraction):
    """The first `fraction` of each task's demos (at least one per task)."""
    if not 0 < fraction <= 1:
        raise ValueError(f"--data-fraction must be in (0, 1], got {fraction}")
    by_task = {}
    for ep in episodes:
        by_task.setdefault(str(ep["task"][0]), []).append(ep)
    return [ep for eps in by_task.values() for ep in eps[:max(1, int(round(len(eps) * fraction)))]]


def clip_index(starts, stride, frames, T):
    """Frame indices (n, frames) of the clips o_t, o_{t+s}, ... for each start t, clamped at T - 1."""
    return np.minimum(np.asarray(starts)[:, None] + stride * np.arange(frames)[None], T - 1)


@torch.no_grad()
def latent_targets(tokenizer, episodes, wcfg, batch=256):
    """l_{t+1:t+H} for every step: the frozen tokenizer's codebook embeddings of the
    clip o_t, o_{t+s}, ..., o_{t+H} (clamped at the episode's end)."""
    out = []
    s, F_ = wcfg.video_stride, wcfg.video_frames
    for ep in episodes:
        frames = tok.frames_to_float(ep["observation.images.base"])                  # (T, 3, H, W)
        T = len(ep["action"])
        idx = clip_index(np.arange(T), s, F_ + 1, len(frames))
        lat = [tokenizer.encode(frames[torch.as_tensor(idx[i:i + batch])], wcfg.latent_target)[1]
               for i in range(0, T, batch)]
        out.append(torch.cat(lat).numpy())                                            # (T, F, L, d_q)
    return out
