"""Training: the two-stage recipe of "Training Objective", as one pipeline (run()):

  demos, clips -> tokenizer (Eq. 1-2) -> video expert -> [latent expert] -> policy (Eq. 4)

  python train.py --mode lawa              # every stage the policy reads, where missing, then the policy
  python train.py --stage tokenizer        # the latent action tokenizer on robot + egocentric video
  python train.py --stage video            # video-expert pre-training on action-free video

A run writes runs/<name>/{ckpt.pt, config.json, metrics.jsonl, loss.png}; the policy
records the hashes of the pre-trained checkpoints it started from. Runs resume from
their checkpoint (--resume, on by default) and stop cleanly on SIGINT/SIGTERM
(trainer.py's loop). torchrun works too (DDP; gloo on CPU, nccl on GPU). The data
(demos, clips, policy samples) is data.py's.
"""
import argparse
import dataclasses
import inspect
import json
import os
import sys
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

import data
import egocentric
import encoders
import experts
import files
import tokenizer as tok
import wam
import xarm_env
from trainer import EMA, Interrupted, Trainer, ddp_setup


@dataclass
class TrainConfig:
    """One run of one stage."""
    stage: str = "policy"           # tokenizer | video | latent | policy
    mode: str = "lawa"              # policy mode: fast | joint | lawa
    preset: str = "default"         # default (the README's 30-minute budget) | full (the passes the learning
                                    # curve asks for; policies under <runs>/full/) | tiny (tests)
    steps: int = 0                  # training steps; 0 = the stage's default for the preset
    batch_size: int = 0             # clips (tokenizer/video) or samples (policy) per step; 0 = the stage's DEFAULT_BATCH
    lr: float = 0.0                 # AdamW peak learning rate (cosine decay, warm-up); 0 = the stage's DEFAULT_LR
    seed: int = 0                   # seeds weights, sampling and noise
    device: str = "cpu"             # cpu | cuda
    data_fraction: float = 1.0      # fraction of demos per task for the policy (few-shot: 0.1)
    out: str = ""                   # run directory; default runs/<name>
    runs: str = "runs"              # where runs live (tokenizer / video / policy)
    resume: bool = True             # continue from <out>/ckpt.pt when it exists
    data: str = "data"              # data root: <data>/robot, <data>/ego
    video_dirs: str = ""            # extra real-video folders (comma-separated) for the tokenizer
    episodes_per_task: int = 200    # demos collected per task when data/robot is missing
    ego_episodes: int = 80          # egocentric clips generated when data/ego is missing
    no_ego: bool = False            # robot video only (egocentric-pre-training ablation, Table 4)
    ego_fraction: float = 1.0       # fraction of the ego clips used (Figure 5)
    robot_share: float = 0.7        # share of robot clips among the tokenizer's samples (rebalancing; the
                                    # paper ~0.2: at 0.2 our synthetic ego clips crowd the arm's motion out of the codes)
    video_robot_share: float = 0.2  # the same among the video expert's pre-training samples
    no_video_pretrain: bool = False  # start the policy's video expert from scratch
    latent_pretrain: bool = False   # LAWA: start the latent expert from a pre-training on the tokenizer's
                                    # latents of action-free video (stage "latent"), as the video expert starts
    log_every: int = 25             # steps between metrics.jsonl rows
    ckpt_every: int = 200           # steps between checkpoints
    ema: float = 0.995              # EMA decay of the policy weights used for evaluation
    augment: int = 0                # random shift of policy images (pixels); off: the base camera is
                                    # fixed, so a shift moves where the block appears to be
    stop_after: int = 0             # stop (checkpointed, resumable) once this step is reached; 0 = never
    tokenizer: tok.TokenizerConfig = field(default_factory=tok.TokenizerConfig)  # the tokenizer's settings
    policy: wam.WAMConfig = field(default_factory=wam.WAMConfig)  # the policy's (model_configs sets its mode, vocabulary)


# The model settings a run may change from the command line, each a flag of its own
# name (--aux flow, --tau-shift-latent 1); defaults and --help come from the model configs.
TOKENIZER_FLAGS = ("codebook_size", "aux", "aux_grad", "refresh_threshold", "encoder", "dinov2_dir", "perceptual")
POLICY_FLAGS = ("tau_shift_latent", "tau_shift_action", "lambda_video", "lambda_latent",
                "use_proprio", "stem_widths", "video_share", "latent_lead", "lead_share", "latent_target")


def make_config(**settings):
    """A TrainConfig from flat settings, as the command line gives them: the names in
    TOKENIZER_FLAGS and POLICY_FLAGS set the nested model configs."""
    t = {k: settings.pop(k) for k in TOKENIZER_FLAGS if k in settings}
    w = {k: settings.pop(k) for k in POLICY_FLAGS if k in settings}
    return TrainConfig(**settings, tokenizer=tok.TokenizerConfig(**t), policy=wam.WAMConfig(**w))


# "default" sizes `train.py --mode lawa` within 30 min on 2 cores: its 3000 policy steps are
# 2.7 passes over the demos. "full" trains 9000 steps (8.2 passes): +23 points for LAWA at seed 0
# and +21 for Fast-WAM, but -1.5 for LAWA at seed 1 (the README): unsettled over seeds. More
# tokenizer steps keep more of the arm's motion in the codes, not measurably more LAWA success.
DEFAULT_STEPS = {"default": {"tokenizer": 600, "video": 500, "latent": 1000, "policy": 3000},
                 "full": {"tokenizer": 600, "video": 500, "latent": 1000, "policy": 9000},
                 "tiny": {"tokenizer": 6, "video": 4, "latent": 4, "policy": 6}}
# With the residual keypoint stem the policy fits faster at 1e-3 than at 3e-4.
DEFAULT_LR = {"tokenizer": 1e-3, "video": 1e-3, "latent": 1e-3, "policy": 1e-3}


# The tokenizer's clips are 5 frames through an encoder and a decoder: 16 keep its
# 600 steps within the budget.
DEFAULT_BATCH = {"default": {"tokenizer": 16, "video": 32, "latent": 32, "policy": 32},
                 "full": {"tokenizer": 16, "video": 32, "latent": 32, "policy": 32},
                 "tiny": {"tokenizer": 4, "video": 4, "latent": 4, "policy": 4}}


def stage_lr(cfg):
    return cfg.lr or DEFAULT_LR[cfg.stage]


def batch_size(cfg):
    return cfg.batch_size or DEFAULT_BATCH[cfg.preset][cfg.stage]


def resolved(cfg, steps):
    """The run's config as it runs (for config.json): --steps, --lr and --batch-size 0 replaced by the stage's defaults."""
    return asdict(dataclasses.replace(cfg, steps=steps, lr=stage_lr(cfg), batch_size=batch_size(cfg)))


def instruction_vocabulary():
    """The policy's language vocabulary: the words of every training instruction."""
    return encoders.build_vocabulary(xarm_env.training_instructions())


def model_configs(cfg, vocab):
    """The run's tokenizer and WAM configs: its mode and vocabulary and the preset's sizes,
    checked to agree on the chunk's shape."""
    t = cfg.tokenizer
    w = dataclasses.replace(cfg.policy, mode=cfg.mode, vocab=vocab)
    if cfg.preset == "tiny":
        t = dataclasses.replace(t, dim=32, heads=2, decoder_layers=1, mask_dim=32)
        w = dataclasses.replace(w, dim=32, heads=2, layers=1, denoise_steps=2)
    # LAWA's latents line up with the chunk (one per transition of the tokenizer's clips):
    # the two configs must agree, and the state is the env's.
    agree = dict(latent_tokens=t.latent_tokens, code_dim=t.code_dim, video_stride=t.robot_stride,
                 horizon=t.robot_stride * (t.clip_frames - 1), state_dim=xarm_env.STATE_DIM)
    wrong = [f"{k} {getattr(w, k)} (the tokenizer's clips need {v})" for k, v in agree.items() if getattr(w, k) != v]
    if wrong:
        raise ValueError("the policy's WAMConfig does not fit the tokenizer's: " + ", ".join(wrong))
    return t, w


def _ego_suffix(cfg):
    return "_noego" if cfg.no_ego else (f"_ego{cfg.ego_fraction:g}" if cfg.ego_fraction < 1 else "")


def _share_suffix(share, default):
    return "" if share == default else f"_rs{share:g}"


def tokenizer_name(cfg):
    t, default = cfg.tokenizer, tok.TokenizerConfig()
    K = "" if t.codebook_size == default.codebook_size else f"_k{t.codebook_size}"
    rs = "" if cfg.no_ego else _share_suffix(cfg.robot_share, TrainConfig.robot_share)  # robot only: no share
    rt = "" if t.refresh_threshold == default.refresh_threshold else f"_rt{t.refresh_threshold:g}"
    return ("tokenizer" + _ego_suffix(cfg) + rs + K + rt + ("" if t.aux == "mask" else f"_{t.aux}")
            + (f"_grad{t.aux_grad:g}" if t.aux_grad and t.aux != "none" else ""))


def video_name(cfg):
    rs = "" if cfg.no_ego else _share_suffix(cfg.video_robot_share, TrainConfig.video_robot_share)
    widths = tuple(cfg.policy.stem_widths)  # the stems are the video expert's: another width, another run
    stem = "" if widths == wam.WAMConfig.stem_widths else "_stem" + "-".join(map(str, widths))
    return "video" + _ego_suffix(cfg) + rs + stem


def latent_name(cfg):
    """The latent expert's pre-training reads one tokenizer and starts from one video expert."""
    kind = "" if cfg.policy.latent_target == "code" else "_" + cfg.policy.latent_target
    return "latent" + tokenizer_name(cfg)[len("tokenizer"):] + video_name(cfg)[len("video"):] + kind


def run_dir(cfg):
    if cfg.out:
        return cfg.out
    name = {"tokenizer": tokenizer_name(cfg), "video": video_name(cfg), "latent": latent_name(cfg),
            "policy": os.path.join("full", cfg.mode) if cfg.preset == "full" else cfg.mode}[cfg.stage]
    return os.path.join(cfg.runs, name)


# ----------------------------------------------------------------------------
# Data
# ----------------------------------------------------------------------------
def ensure_data(cfg):
    robot, ego = os.path.join(cfg.data, "robot"), os.path.join(cfg.data, "ego")
    rank, world = ddp_setup(cfg)
    if rank != 0:  # rank 0 collects; the others wait for it
        torch.distributed.barrier()
        return robot, ego
    info_path = os.path.join(robot, "info.json")
    if not os.path.exists(info_path):
        print(f"no demos in {robot}: collecting {cfg.episodes_per_task} per task", file=sys.stderr)
        experts.collect_demos(robot, cfg.episodes_per_task)
    elif (v := files.read_json(info_path).get("benchmark_version")) != xarm_env.BENCHMARK_VERSION:
        raise ValueError(f"{robot} holds demos of benchmark version {v}, not {xarm_env.BENCHMARK_VERSION} "
                         f"(xarm_env.BENCHMARK_VERSION): delete {robot} and rerun to collect them again")
    if not cfg.no_ego and not os.path.exists(os.path.join(ego, "info.json")):
        print(f"no egocentric clips in {ego}: generating {cfg.ego_episodes}", file=sys.stderr)
        egocentric.collect_ego(ego, cfg.ego_episodes)
    if world > 1:
        torch.distributed.barrier()
    return robot, ego


def video_sources(cfg, robot_stride, robot_share, split="train"):
    robot, ego = ensure_data(cfg)
    dirs = [d for d in cfg.video_dirs.split(",") if d]
    sources = data.load_sources(robot, ego, dirs, split=split, ego_fraction=cfg.ego_fraction, use_ego=not cfg.no_ego)
    return data.align_and_weight(sources, robot_stride, robot_share)


def alignment(sources):
    """What speed alignment and rebalancing chose per source, for config.json."""
    return {s.name: {"stride": s.stride, "motion_px_per_frame": s.motion, "weight": s.weight,
                     "episodes": len(s.episodes)} for s in sources}


# ----------------------------------------------------------------------------
# Stage 1: the latent action tokenizer, Eq. (2)
# ----------------------------------------------------------------------------
def refresh_due(step, total, every):
    """Dead codes are refreshed every `every` steps, but never after the last one: a
    code reset then is never trained, and the saved codebook's usage would count it."""
    return step % every == 0 and step < total


def train_tokenizer(cfg):
    tcfg, _ = model_configs(cfg, [])
    out = run_dir(cfg)
    steps = cfg.steps or DEFAULT_STEPS[cfg.preset]["tokenizer"]
    sources = video_sources(cfg, tcfg.robot_stride, cfg.robot_share)
    aligned = alignment(sources)
    print("speed alignment / rebalancing:", json.dumps(aligned), file=sys.stderr)
    torch.manual_seed(cfg.seed)
    model = tok.LatentActionTokenizer(tcfg).to(cfg.device)
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "config.json"), {"train": resolved(cfg, steps), "tokenizer": asdict(tcfg),
                                                  "sources": aligned})
    sampler = data.ClipSampler(sources, tcfg.clip_frames, flip=True)  # half mirrored: the mask head overfits 72 ego clips less
    trainer = Trainer(cfg, model, out, stage_lr(cfg), extra_state={"config": asdict(tcfg), "sources": json.dumps(aligned)})
    bs = batch_size(cfg)

    def batch_fn(step, rng):
        sampler.rng = rng
        b = {k: v.to(cfg.device) for k, v in sampler.sample(bs).items()}
        loss, logs = trainer.ddp(b["frames"], b["masks"], b["valid"])
        idx = logs.pop("indices")
        K = tcfg.codebook_size
        logs["usage"] = float((torch.bincount(idx.flatten(), minlength=K) > 0).float().mean())
        logs["perplexity"] = tok.perplexity(idx, K)
        return loss, logs

    def on_step(step):
        if refresh_due(step, steps, tcfg.refresh_every):
            n = model.nsvq.refresh()
            if torch.distributed.is_initialized():  # every rank keeps rank 0's codebook
                torch.distributed.broadcast(model.nsvq.codebook.data, 0)
            return {"refreshed": n}

    out = trainer.run(steps, batch_fn, "tokenizer", ["loss", "l1", "perc", "aux"], on_step)
    if trainer.rank == 0:
        tokenizer_preview(model, sources, os.path.join(out, "preview.png"))
    return out


@torch.no_grad()
def tokenizer_preview(model, sources, path, n=6):
    """Columns: clips from every source in turn. Rows: o_{k-1}, o_k, o_k decoded with
    the true latent, with a latent shuffled across the batch, predicted and target masks."""
    import cv2
    model.eval()
    sampler = data.ClipSampler(sources, 2, seed=1)
    picks = [sampler.clip(i % len(sources), *_start(sampler, i % len(sources))) for i in range(n)]
    frames = tok.frames_to_float(np.stack([p[0] for p in picks]))                     # (n, T, 3, H, W)
    masks = torch.from_numpy(np.stack([p[1] for p in picks]))
    prev, target = frames[:, 0], frames[:, 1]
    _, lat = model.encode(frames)
    pred, mask = model.decode(prev, lat[:, 0])
    pred_s, _ = model.decode(prev, lat[:, 0].roll(1, 0))
    gray = lambda m: m.float()[:, None].expand(-1, 3, -1, -1)
    rows = [prev, target, pred, pred_s] + ([gray(mask), gray(masks[:, 1])] if mask is not None else [])
    grid = torch.cat([torch.cat(list(r), 2) for r in rows], 1)                       # (3, rows*H, n*W)
    img = (grid.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
    img = cv2.resize(img, (img.shape[1] * 3, img.shape[0] * 3), interpolation=cv2.INTER_NEAREST)
    with files.atomic_path(path) as tmp:
        cv2.imwrite(tmp, img[..., ::-1])


def _start(sampler, si):
    """A random clip start in source si that has a real next frame."""
    for _ in range(100):
        e, t = sampler._random_start(si)
        if t + sampler.sources[si].stride < len(sampler.sources[si].episodes[e]):
            return e, t
    return e, 0


# ----------------------------------------------------------------------------
# Stage 1b: video-expert pre-training on action-free video
# ----------------------------------------------------------------------------
def train_video(cfg):
    vocab = instruction_vocabulary()
    tcfg, wcfg = model_configs(cfg, vocab)
    wcfg = dataclasses.replace(wcfg, mode="fast")  # only the video expert is trained here
    out = run_dir(cfg)
    steps = cfg.steps or DEFAULT_STEPS[cfg.preset]["video"]
    sources = video_sources(cfg, wcfg.video_stride, cfg.video_robot_share)
    torch.manual_seed(cfg.seed)
    model = wam.WorldActionModel(wcfg).to(cfg.device)
    nhwc = channels_last(model)
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "config.json"), {"train": resolved(cfg, steps), "wam": asdict(wcfg),
                                                  "sources": alignment(sources)})
    sampler = data.ClipSampler(sources, wcfg.video_frames + 1)
    trainer = Trainer(cfg, model, out, stage_lr(cfg), extra_state={"config": asdict(wcfg)})
    bs = batch_size(cfg)

    def batch_fn(step, rng):
        f, valid, words = data.clip_batch(sampler, rng, bs, cfg.device)
        return trainer.ddp(nhwc({"base": f[:, 0], "words": words, "future": f[:, 1:], "future_valid": valid}))

    return trainer.run(steps, batch_fn, "video pre-training", ["loss", "loss_video"])


def expert_part(key, expert):
    """Whether a state-dict key belongs to one expert: its inputs, outputs and buffers
    (`video_*`, `latent_*`), its block in every joint layer, its time embedding."""
    return key.startswith(f"{expert}_") or f".experts.{expert}." in key or key.startswith(f"time_mlp.{expert}.")


def load_expert(model, path, expert):
    """Copy one pre-trained expert (for the latent expert with its targets' normalisation,
    `latent_mean` / `latent_std`) from the checkpoint at `path` into a policy."""
    state = files.load_checkpoint(path)["model"]
    own = model.state_dict()
    keep = {k: v for k, v in state.items() if expert_part(k, expert) and k in own and own[k].shape == v.shape}
    model.load_state_dict(keep, strict=False)
    return len(keep)


def finished(path):
    return os.path.exists(path) and bool(files.load_checkpoint(path).get("done"))


def train_latent(cfg):
    """Pre-train LAWA's latent expert (Eq. (3) for m = lat alone) on the frozen tokenizer's
    latents of action-free clips, robot and egocentric, at the tokenizer's robot share: the
    latent expert learns to imagine l_{t+1:t+H} from o_t before any action is seen. It
    reads o_t through the pre-trained video expert, frozen here, as the policy starts it."""
    vocab = instruction_vocabulary()
    tcfg, wcfg = model_configs(cfg, vocab)
    wcfg = dataclasses.replace(wcfg, mode="lawa")
    out = run_dir(cfg)
    steps = cfg.steps or DEFAULT_STEPS[cfg.preset]["latent"]
    tpath, vpath = (os.path.join(cfg.runs, n(cfg), "ckpt.pt") for n in (tokenizer_name, video_name))
    tokenizer = tok.LatentActionTokenizer.from_checkpoint(tpath)
    sources = video_sources(cfg, wcfg.video_stride, cfg.robot_share)
    torch.manual_seed(cfg.seed)
    model = wam.WorldActionModel(wcfg).to(cfg.device)
    load_expert(model, vpath, "video")
    for name, p in model.named_parameters():  # only the latent expert learns
        p.requires_grad_(expert_part(name, "latent"))
    sampler = data.ClipSampler(sources, wcfg.video_frames + 1, seed=cfg.seed)
    with torch.no_grad():  # the targets' normalisation, from the pre-training mix (the policy keeps it)
        flat = torch.cat([tokenizer.encode(sampler.sample(64)["frames"], wcfg.latent_target)[1].reshape(-1, wcfg.code_dim)
                          for _ in range(8)])
    model.latent_mean.copy_(flat.mean(0))
    model.latent_std.copy_(flat.std(0) + 1e-3)
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "config.json"), {"train": resolved(cfg, steps), "wam": asdict(wcfg),
                                                  "sources": alignment(sources), "tokenizer": tpath, "video": vpath})
    trainer = Trainer(cfg, model, out, stage_lr(cfg), extra_state={"config": asdict(wcfg), "tokenizer": tpath})
    bs = batch_size(cfg)

    def batch_fn(step, rng):
        f, valid, words = data.clip_batch(sampler, rng, bs, cfg.device)
        with torch.no_grad():
            latent = tokenizer.encode(f, wcfg.latent_target)[1]                        # (B, F, L, d_q)
        return trainer.ddp({"base": f[:, 0], "words": words, "latent": latent, "latent_valid": valid})

    return trainer.run(steps, batch_fn, "latent pre-training", ["loss", "loss_latent"])


# ----------------------------------------------------------------------------
# Stage 2: the policy, Eq. (4)
# ----------------------------------------------------------------------------
def channels_last(model):
    """The observation stems' convolutions in NHWC, the layout oneDNN's CPU kernels prefer
    (the same weights and arithmetic as NCHW). Training only: inference keeps NCHW, whose
    batch invariance evaluate.py relies on. Returns a function that lays a batch's
    images out to match."""
    for stem in model.video_obs_stem.values():
        stem.to(memory_format=torch.channels_last)
    return lambda b: {k: v.contiguous(memory_format=torch.channels_last) if k in ("base", "wrist") and v is not None
                      else v for k, v in b.items()}


def train_policy(cfg):
    vocab = instruction_vocabulary()
    tcfg, wcfg = model_configs(cfg, vocab)
    out = run_dir(cfg)
    steps = cfg.steps or DEFAULT_STEPS[cfg.preset]["policy"]
    robot, _ = ensure_data(cfg)
    episodes = data.select_demos(files.load_dataset(robot), cfg.data_fraction)
    extra = {"config": asdict(wcfg), "train": json.dumps(asdict(cfg))}
    latents = None
    if cfg.mode == "lawa":
        tpath = os.path.join(cfg.runs, tokenizer_name(cfg), "ckpt.pt")
        tokenizer = tok.LatentActionTokenizer.from_checkpoint(tpath)
        latents = data.latent_targets(tokenizer, episodes, wcfg)
        extra["tokenizer"] = tpath
    vpath = os.path.join(cfg.runs, video_name(cfg), "ckpt.pt")
    lpath = os.path.join(cfg.runs, latent_name(cfg), "ckpt.pt")
    torch.manual_seed(cfg.seed)
    model = wam.WorldActionModel(wcfg).to(cfg.device)
    if not cfg.no_video_pretrain:
        n = load_expert(model, vpath, "video")
        print(f"video expert initialised from {vpath} ({n} tensors)", file=sys.stderr)
    # Normalisation from the training demos.
    states = np.concatenate([ep["observation.state"] for ep in episodes])
    model.state_mean.copy_(torch.as_tensor(states.mean(0)))
    model.state_std.copy_(torch.as_tensor(states.std(0) + 1e-3))
    if cfg.mode == "lawa" and cfg.latent_pretrain:  # its normalisation comes with it
        n = load_expert(model, lpath, "latent")
        extra["latent_pretrain"] = lpath
        print(f"latent expert initialised from {lpath} ({n} tensors)", file=sys.stderr)
    elif latents is not None:
        flat = np.concatenate([l.reshape(-1, wcfg.code_dim) for l in latents])
        model.latent_mean.copy_(torch.as_tensor(flat.mean(0)))
        model.latent_std.copy_(torch.as_tensor(flat.std(0) + 1e-3))
    os.makedirs(out, exist_ok=True)
    frames = sum(len(ep["action"]) for ep in episodes)
    used = {"tokenizer": cfg.mode == "lawa", "video": not cfg.no_video_pretrain,
            "latent": cfg.mode == "lawa" and cfg.latent_pretrain}
    extra["parents"] = {k: {"path": p, "sha256": files.file_hash(p)}  # which pre-trained parts this policy read
                        for k, p in (("tokenizer", extra.get("tokenizer")), ("video", vpath), ("latent", lpath)) if used[k]}
    files.write_json(os.path.join(out, "config.json"), {"train": resolved(cfg, steps), "wam": asdict(wcfg),
                                                  "demos": len(episodes), "demo_frames": frames,
                                                  "passes": steps * batch_size(cfg) / frames,
                                                  "parents": extra["parents"]})
    samples = data.PolicyData(episodes, wcfg, latents)
    nhwc = channels_last(model)
    ema = EMA(model, cfg.ema)
    trainer = Trainer(cfg, model, out, stage_lr(cfg), extra_state=extra, ema=ema)
    bs = batch_size(cfg)

    def batch_fn(step, rng):
        b = samples.sample(rng, bs, cfg.augment)
        b["words"] = model.words(b.pop("instruction"))
        b = {k: v.to(cfg.device) for k, v in b.items()}
        return trainer.ddp(nhwc(b))

    return trainer.run(steps, batch_fn, f"policy {cfg.mode}", ["loss", "loss_video", "loss_latent", "loss_action"])


# ----------------------------------------------------------------------------
# The pipeline, in order
# ----------------------------------------------------------------------------
STAGES = {"tokenizer": train_tokenizer, "video": train_video, "latent": train_latent, "policy": train_policy}


def stages_read(cfg):
    """The stages whose checkpoints cfg.stage starts from, in the pipeline's order."""
    lawa = cfg.mode == "lawa"
    reads = {"tokenizer": (), "video": (), "latent": ("tokenizer", "video"),
             "policy": tuple(s for s, used in (("tokenizer", lawa), ("video", not cfg.no_video_pretrain),
                                               ("latent", lawa and cfg.latent_pretrain)) if used)}
    return reads[cfg.stage]


def run(cfg):
    """The pipeline up to cfg.stage, in order:

      demos, clips   the expert's demos and the egocentric clips, made where data/ lacks them
      tokenizer      Eq. (1)-(2) on action-free video: LAWA's latent targets
      video          the video expert on action-free video: every mode's starting point
      latent         (--latent-pretrain) LAWA's latent expert on the tokenizer's latents
      policy         Eq. (4) on the demos, in the mode asked for

    Each stage cfg.stage reads runs first, at its defaults, where no finished run of it
    exists; a stage interrupted resumes from its checkpoint. Returns cfg.stage's run directory."""
    ensure_data(cfg)
    for stage in stages_read(cfg):
        before = dataclasses.replace(cfg, stage=stage, out="", steps=0, lr=0.0, resume=True)
        if not finished(os.path.join(run_dir(before), "ckpt.pt")):
            print(f"no finished {stage} run at {run_dir(before)}: running it first", file=sys.stderr)
            STAGES[stage](before)
    return STAGES[cfg.stage](cfg)


# ----------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------


def field_comments(cls):
    """{field: its comment in the class's source}, continuation lines joined: the
    dataclass's comments are the command line's --help, written once."""
    out, last = {}, None
    for line in inspect.getsource(cls).splitlines():
        code, _, comment = line.partition("#")
        name = code.split(":")[0].strip()
        if name:  # a field's line (a continuation line has no code)
            last = name if name.isidentifier() else None
        if last and comment:
            out[last] = (out.get(last, "") + " " + comment.strip()).strip()
    return out


def int_tuple(text):
    """A comma-separated list of positive integers, as --stem-widths 16,32,64 gives it."""
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


# Flags --help leaves to --help-advanced: data generation, logging, the rebalancing
# shares, and every model setting (the ablations' knobs).
ADVANCED = ("video_dirs", "episodes_per_task", "ego_episodes", "robot_share", "video_robot_share",
            "no_video_pretrain", "log_every", "ckpt_every", "ema", "augment") + TOKENIZER_FLAGS + POLICY_FLAGS


def parse_config(argv=None):
    """Every TrainConfig field, and the model settings in TOKENIZER_FLAGS and
    POLICY_FLAGS, as a flag (--data-fraction 0.1 or --data-fraction=0.1)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    advanced = "--help-advanced" in argv
    p = argparse.ArgumentParser(description="Train the LAWA tokenizer, video expert or policy "
                                "(every stage it reads first, where missing).")
    p.add_argument("--help-advanced", action="help", help="show every flag, the model settings' too, and exit")
    group = p.add_argument_group("advanced (shown by --help-advanced)")
    own = [f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("tokenizer", "policy")]
    flags = []  # (field, its class's comments)
    for cls, names in ((TrainConfig, own), (tok.TokenizerConfig, TOKENIZER_FLAGS), (wam.WAMConfig, POLICY_FLAGS)):
        comments = field_comments(cls)
        flags += [(f, comments) for f in dataclasses.fields(cls) if f.name in names]
    for f, comments in flags:
        flag = "--" + f.name.replace("_", "-")
        text = comments.get(f.name, "").replace("%", "%%")  # argparse formats help with %
        hidden = f.name in ADVANCED and not advanced
        where = group if f.name in ADVANCED else p
        add = (lambda *a, help, **k: where.add_argument(*a, help=argparse.SUPPRESS, **k)) if hidden else where.add_argument
        if f.type in (bool, "bool"):
            # Not BooleanOptionalAction: it reads any flag spelt --no-... as False,
            # which would turn --no-ego into "use ego".
            add(flag, dest=f.name, action="store_true", default=f.default, help=text)
            if f.default:
                add("--no-" + flag[2:], dest=f.name, action="store_false", help="the opposite of " + flag)
        else:
            typ = {"int": int, "float": float, "str": str, "tuple": int_tuple}.get(f.type, f.type) \
                if isinstance(f.type, str) else {tuple: int_tuple}.get(f.type, f.type)
            add(flag, type=typ, default=f.default, help=text + f" (default: {f.default!r})")
    cfg = make_config(**vars(p.parse_args(argv)))
    t, w = cfg.tokenizer, cfg.policy
    checks = [(cfg.stage in STAGES, f"unknown --stage {cfg.stage!r}; choose {', '.join(STAGES)}"),
              (cfg.mode in wam.MODES, f"unknown --mode {cfg.mode!r}; choose from {', '.join(wam.MODES)}"),
              (0 < cfg.data_fraction <= 1, f"--data-fraction must be in (0, 1], got {cfg.data_fraction}"),
              (0 < cfg.ego_fraction <= 1, f"--ego-fraction must be in (0, 1], got {cfg.ego_fraction}"),
              (t.aux in ("mask", "flow", "none"), f"unknown --aux {t.aux!r}; choose mask, flow or none"),
              (0 <= t.aux_grad <= 1, f"--aux-grad must be in [0, 1], got {t.aux_grad}"),
              (t.codebook_size >= 2, f"--codebook-size must be >= 2, got {t.codebook_size}"),
              (0 <= t.refresh_threshold < 1, f"--refresh-threshold must be in [0, 1), got {t.refresh_threshold}"),
              (t.encoder in ("vit", "dinov2"), f"unknown --encoder {t.encoder!r}; choose vit or dinov2"),
              (t.perceptual in ("ssim", "lpips"), f"unknown --perceptual {t.perceptual!r}; choose ssim or lpips"),
              (cfg.preset in DEFAULT_STEPS, f"unknown --preset {cfg.preset!r}; choose {', '.join(DEFAULT_STEPS)}"),
              (cfg.steps >= 0, f"--steps must be >= 0, got {cfg.steps}"),
              (cfg.lr >= 0, f"--lr must be >= 0 (0 = the stage's default), got {cfg.lr}"),
              (cfg.batch_size >= 0, f"--batch-size must be >= 0 (0 = the stage's default), got {cfg.batch_size}"),
              (w.tau_shift_action > 0, f"--tau-shift-action must be > 0, got {w.tau_shift_action}"),
              (w.tau_shift_latent > 0, f"--tau-shift-latent must be > 0, got {w.tau_shift_latent}"),
              (w.lambda_video >= 0, f"--lambda-video must be >= 0, got {w.lambda_video}"),
              (w.lambda_latent >= 0, f"--lambda-latent must be >= 0, got {w.lambda_latent}"),
              (0 < w.video_share <= 1, f"--video-share must be in (0, 1], got {w.video_share}"),
              (0 <= w.latent_lead < 1, f"--latent-lead must be in [0, 1), got {w.latent_lead}"),
              (w.latent_target in ("code", "h"), f"unknown --latent-target {w.latent_target!r}; choose code or h"),
              (0 <= w.lead_share <= 1, f"--lead-share must be in [0, 1], got {w.lead_share}"),
              (0 <= cfg.robot_share <= 1, f"--robot-share must be in [0, 1], got {cfg.robot_share}"),
              (0 <= cfg.video_robot_share <= 1, f"--video-robot-share must be in [0, 1], got {cfg.video_robot_share}"),
              (cfg.seed >= 0, f"--seed must be >= 0, got {cfg.seed}"),
              (len(w.stem_widths) == 3 and all(c % 8 == 0 for c in w.stem_widths),
               f"--stem-widths must be three multiples of 8 (GroupNorm's 8 groups), got {w.stem_widths}"),
              (cfg.device == "cpu" or torch.cuda.is_available(), f"--device {cfg.device} asked for, but CUDA is not available")]
    for ok, msg in checks:
        if not ok:
            p.error(msg)
    return cfg


def main(argv=None):
    cfg = parse_config(argv)
    try:
        out = run(cfg)
    except Interrupted as e:
        return 130 if e.by_signal else 0
    except (FileNotFoundError, ValueError, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    print(f"done: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
