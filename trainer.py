"""The training loop every stage of train.py shares: AdamW with warm-up and cosine
decay, per-step seeding (a resumed run reproduces an uninterrupted one), gradient
clipping, a NaN guard, an EMA of the weights, metrics.jsonl and a loss plot, atomic
checkpoints, a clean stop on SIGINT/SIGTERM, and DDP under torchrun.
"""
import json
import math
import os
import signal
import sys
import time

import numpy as np
import torch

import files


class Interrupted(Exception):
    """Training stopped early (signal or --stop-after) with a checkpoint to resume from."""

    def __init__(self, by_signal):
        super().__init__("interrupted")
        self.by_signal = by_signal


class StopFlag:
    """SIGINT / SIGTERM set a flag; the loop checkpoints at the next step and exits."""

    def __init__(self):
        self.stop = False
        self._old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handler(self, signum, frame):
        self.stop = True

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)


def lr_at(step, total, peak, warmup=100):
    if step < warmup:
        return peak * (step + 1) / warmup
    return peak * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup))))


def plot_losses(metrics_path, png_path, keys):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [json.loads(l) for l in open(metrics_path)]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for k in keys:
        pts = [(r["step"], r[k]) for r in rows if k in r]
        if pts:
            ax.plot(*zip(*pts), label=k)
    ax.set_xlabel("step"), ax.set_ylabel("loss"), ax.set_yscale("log"), ax.legend(), ax.grid(alpha=0.3)
    files.save_figure(fig, png_path)


def ddp_setup(cfg):
    """torchrun sets WORLD_SIZE / RANK; returns (rank, world)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if cfg.device.startswith("cuda") else "gloo")
    return (torch.distributed.get_rank() if world > 1 else 0), world


class Trainer:
    """The loop shared by the three stages: AdamW, cosine LR, per-step seeding (so
    a resumed run reproduces an uninterrupted one), NaN guard, atomic checkpoints."""

    def __init__(self, cfg, model, out, lr, extra_state=None, ema=None):
        self.cfg, self.model, self.out = cfg, model, out
        self.rank, self.world = ddp_setup(cfg)
        # Some parameters are idle in some stages (e.g. the action expert in video
        # pre-training), hence find_unused_parameters.
        self.ddp = (torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
                    if self.world > 1 else model)
        self.lr = lr
        # foreach: the multi-tensor update (the single-tensor loop's results, bit for bit,
        # in a few kernel launches instead of a dozen per parameter; not the default on CPU)
        self.opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=self.lr,
                                     weight_decay=0.01, foreach=True)
        self.ema = ema
        self.step = 0
        self.interrupted = False
        self.extra_state = extra_state or {}
        os.makedirs(out, exist_ok=True)
        self.ckpt = os.path.join(out, "ckpt.pt")
        self.metrics = os.path.join(out, "metrics.jsonl")
        if cfg.resume and os.path.exists(self.ckpt):
            state = files.load_checkpoint(self.ckpt)
            model.load_state_dict(state["model"])
            self.opt.load_state_dict(state["optimizer"])
            if ema is not None and "ema" in state:
                ema.load_state_dict(state["ema"])
            self.step = int(state["step"])
            self._truncate_metrics()
        elif self.rank == 0 and os.path.exists(self.metrics):
            os.remove(self.metrics)

    def _truncate_metrics(self):
        """Drop metric rows written after the checkpoint we resume from."""
        if os.path.exists(self.metrics) and self.rank == 0:
            rows = [l for l in open(self.metrics) if json.loads(l)["step"] <= self.step]
            files.write_text(self.metrics, "".join(rows))

    def save(self, done=False):
        if self.rank != 0:
            return
        state = {"model": self.model.state_dict(), "optimizer": self.opt.state_dict(), "step": self.step,
                 "done": done, **self.extra_state}
        if self.ema is not None:
            state["ema"] = self.ema.state_dict()
        files.save_checkpoint(state, self.ckpt)

    def run(self, total, batch_fn, desc, loss_keys, on_step=None):
        """Every stage's ending: fit to `total` steps (Interrupted if stopped early, with a
        checkpoint to resume from), plot the losses named, return the run directory."""
        if not self.fit(total, batch_fn, desc, on_step):
            raise Interrupted(self.interrupted)
        if self.rank == 0:
            plot_losses(self.metrics, os.path.join(self.out, "loss.png"), loss_keys)
        return self.out

    def fit(self, total, batch_fn, desc, on_step=None):
        """batch_fn(step, rng) -> loss, logs. Returns True when all steps ran."""
        from tqdm import tqdm
        cfg, stop = self.cfg, StopFlag()
        bar = tqdm(total=total, initial=self.step, desc=desc, disable=self.rank != 0, dynamic_ncols=True)
        t0, s0 = time.time(), self.step
        try:
            while self.step < total:
                if stop.stop or (cfg.stop_after and self.step >= cfg.stop_after):
                    self.save()
                    print(f"\nstopped at step {self.step}; resume with the same command", file=sys.stderr)
                    self.interrupted = stop.stop
                    return False
                # Per-step seeding: sampling and noise depend only on (seed, rank, step).
                rng = np.random.default_rng([cfg.seed, self.rank, self.step])
                torch.manual_seed(cfg.seed * 1_000_003 + self.rank * 7919 + self.step)
                for g in self.opt.param_groups:
                    g["lr"] = lr_at(self.step, total, self.lr)
                self.model.train()
                loss, logs = batch_fn(self.step, rng)
                if not torch.isfinite(loss):
                    raise FloatingPointError(
                        f"loss is {loss.item()} at step {self.step}; stopped, last good checkpoint kept at {self.ckpt}")
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
                self.opt.step()
                if self.ema is not None:
                    self.ema.update(self.model)
                self.step += 1
                if on_step is not None:
                    logs.update(on_step(self.step) or {})
                sps = (self.step - s0) / max(time.time() - t0, 1e-6)
                bar.set_postfix(loss=f"{loss.item():.4f}", **{k: f"{v:.3g}" for k, v in logs.items()
                                                               if k in ("usage", "l1", "perplexity")},
                                sps=f"{sps:.2f}")
                bar.update(1)
                if self.rank == 0 and (self.step % cfg.log_every == 0 or self.step == total):
                    with open(self.metrics, "a") as f:
                        f.write(json.dumps({"step": self.step, "loss": loss.item(), "lr": lr_at(self.step - 1, total, self.lr),
                                            "steps_per_s": sps, **logs}) + "\n")
                if self.step % cfg.ckpt_every == 0:
                    self.save()
            self.save(done=True)
            return True
        finally:
            bar.close()
            stop.restore()


class EMA:
    """Exponential moving average of the parameters; buffers (the normalisation
    statistics) are copied as they are, not averaged."""
    def __init__(self, model, decay):
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self.params = {k for k, _ in model.named_parameters()}

    @torch.no_grad()
    def update(self, model):
        # One fused multi-tensor call each for the parameters: the same arithmetic per
        # element as a loop of mul_ / add_, without a few hundred small kernel launches.
        state = model.state_dict()
        keys = [k for k in state if k in self.params]
        shadow = [self.shadow[k] for k in keys]
        torch._foreach_mul_(shadow, self.decay)
        torch._foreach_add_(shadow, [state[k].detach() for k in keys], alpha=1 - self.decay)
        for k, v in state.items():
            if k not in self.params:
                self.shadow[k].copy_(v)

    def state_dict(self):
        return self.shadow

    def load_state_dict(self, sd):
        for k in self.shadow:
            self.shadow[k].copy_(sd[k])
