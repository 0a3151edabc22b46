"""What one policy training step costs: forward FLOPs (torch's FlopCounterMode) and
milliseconds per step (forward, backward, gradient clipping, AdamW) on a synthetic
batch of the policy's shapes, at the given model settings. The data pipeline is timed
on its own from the demos in data/robot, if present.

  python experiments/step_cost.py --mode lawa                    # today's defaults
  python experiments/step_cost.py --mode lawa --stem-widths 16,32,64 --video-share 0.25
  python experiments/step_cost.py --mode lawa --cached-stems     # what a frozen, cached o_t encoder would leave
  OMP_NUM_THREADS=1 python experiments/step_cost.py --mode lawa  # one thread (two such jobs side by side)
"""
import argparse
import dataclasses
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import train  # noqa: E402
import wam  # noqa: E402


def synthetic_batch(cfg, B, gen):
    """A batch of the policy's shapes (images in [0, 1], all targets valid)."""
    F_, L = cfg.video_frames, cfg.latent_tokens
    return {"base": torch.rand(B, 3, cfg.image_size, cfg.image_size, generator=gen),
            "wrist": torch.rand(B, 3, cfg.image_size, cfg.image_size, generator=gen),
            "words": torch.randint(2, len(cfg.vocab) + 2, (B, 6), generator=gen),
            "state": torch.randn(B, cfg.state_dim, generator=gen),
            "future": torch.rand(B, F_, 3, cfg.image_size, cfg.image_size, generator=gen),
            "future_valid": torch.ones(B, F_, dtype=torch.bool),
            "latent": torch.randn(B, F_, L, cfg.code_dim, generator=gen),
            "latent_valid": torch.ones(B, F_, dtype=torch.bool),
            "action": torch.rand(B, cfg.horizon, cfg.action_dim, generator=gen) * 2 - 1,
            "action_valid": torch.ones(B, cfg.horizon, dtype=torch.bool)}


class CachedStem(torch.nn.Module):
    """A stem replaced by its outputs on one batch, held fixed: the step of a policy whose
    observation encoder is frozen and computed once per demo frame (no convolutions, no
    gradient through them). An upper bound on that lever's saving: the cache's lookup is free."""

    def __init__(self, stem, images):
        super().__init__()
        with torch.no_grad():
            self.out = stem(images)

    def forward(self, x, lang=None):
        return self.out


def forward_gflop(model, batch):
    from torch.utils.flop_counter import FlopCounterMode
    counter = FlopCounterMode(display=False)
    with counter:
        model(batch)
    return counter.get_total_flops() / 1e9


def step_ms(model, batch, steps, warmup=3):
    """Median milliseconds of a training step over `steps` steps after `warmup`."""
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.01, foreach=True)
    times = []
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        loss, _ = model(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        if i >= warmup:
            times.append(1000 * (time.perf_counter() - t0))
    return float(np.median(times))


def data_ms(wcfg, batch, n=20, data="data/robot"):
    """Median milliseconds of one PolicyData.sample from the demos (None if none are collected)."""
    if not os.path.exists(os.path.join(data, "info.json")):
        return None
    import files
    episodes = files.load_dataset(data)
    latents = [np.zeros((len(ep["action"]), wcfg.video_frames, wcfg.latent_tokens, wcfg.code_dim), np.float32)
               for ep in episodes]
    pdata = data.PolicyData(episodes, wcfg, latents)
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        pdata.sample(np.random.default_rng(i), batch)
        times.append(1000 * (time.perf_counter() - t0))
    return float(np.median(times))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", default="lawa", choices=wam.MODES)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--steps", type=int, default=10, help="timed steps (after 3 of warm-up)")
    p.add_argument("--stem-widths", default="", help="e.g. 16,32,64 (default: WAMConfig's)")
    p.add_argument("--video-share", type=float, default=None, help="WAMConfig.video_share (default: its default)")
    p.add_argument("--cached-stems", action="store_true",
                   help="the observation stems replaced by fixed outputs (a frozen, cached encoder's step)")
    p.add_argument("--data", action="store_true", help="also time the data pipeline on data/robot")
    p.add_argument("--compile", action="store_true", help="torch.compile the model (the compile is in the warm-up)")
    a = p.parse_args(argv)
    if a.batch_size < 1 or a.steps < 1:
        p.error("--batch-size and --steps must be >= 1")
    cfg = train.make_config(mode=a.mode)
    _, wcfg = train.model_configs(cfg, train.instruction_vocabulary())
    over = {}
    if a.stem_widths:
        over["stem_widths"] = tuple(int(c) for c in a.stem_widths.split(","))
    if a.video_share is not None:
        over["video_share"] = a.video_share
    wcfg = dataclasses.replace(wcfg, **over)
    torch.manual_seed(0)
    model = wam.WorldActionModel(wcfg).train()
    nhwc = train.channels_last(model)
    batch = nhwc(synthetic_batch(wcfg, a.batch_size, torch.Generator().manual_seed(0)))
    if a.cached_stems:
        model.video_obs_stem = torch.nn.ModuleDict({c: CachedStem(model.video_obs_stem[c], batch[c])
                                                    for c in ("base", "wrist")})
    gflop = forward_gflop(model, batch)
    ms = step_ms(torch.compile(model) if a.compile else model, batch, a.steps)
    dms = data_ms(wcfg, a.batch_size) if a.data else None
    print(f"mode {a.mode}  batch {a.batch_size}  stem {tuple(wcfg.stem_widths)}{' cached' * a.cached_stems}  "
          f"video_share {wcfg.video_share:g}  "
          f"threads {torch.get_num_threads()}")
    print(f"forward GFLOP {gflop:.2f}  step {ms:.1f} ms ({1000 / ms:.2f} steps/s)"
          + ("" if dms is None else f"  data {dms:.1f} ms per batch"))


if __name__ == "__main__":
    main()
