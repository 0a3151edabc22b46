"""Table 5 (Experiments, "Inference Efficiency"): per-chunk latency of the three modes,
observation in and action chunk out, the modes' calls interleaved so that a drift of the
machine's speed hits them alike; where the time goes (o_t encoded once, then each
denoising step), GFLOP per chunk and torch operators per step.

  python experiments/latency.py                  # batch 1 and the evaluation's batch, 30 chunks each
  python experiments/latency.py --compile        # also torch.compile'd denoising steps

Policies from <runs>/<mode>/ckpt.pt where they exist, else at random init (latency does
not depend on the weights).
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import batched  # noqa: E402
import files  # noqa: E402
import train  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402


def measure_latency(fns, n=30, warmup=5, sync=lambda: None):
    """Median wall time (ms) of each callable, calls interleaved round-robin after warm-up
    (which also absorbs torch.compile's first calls); sync() waits for a GPU."""
    times = {k: [] for k in fns}
    for i in range(warmup + n):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            sync()
            dt = time.perf_counter() - t0
            if i >= warmup:
                times[k].append(dt)
    return {k: 1000 * float(np.median(v)) for k, v in times.items()}


def chunk_flops(fn):
    """Floating-point operations of one call (matmuls, convolutions and attention, as
    torch's FlopCounterMode counts them): hardware-independent, unlike milliseconds."""
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def latency_models(runs, device="cpu"):
    """Each mode's policy from <runs>/<mode>/ckpt.pt, or at random init where none exists
    or `runs` is None (latency does not depend on the weights); loaded once for every row
    of Table 5."""
    vocab = train.instruction_vocabulary()
    models, source = {}, {}
    for mode in wam.MODES:
        path = os.path.join(runs or "", mode, "ckpt.pt")
        if runs and os.path.exists(path):
            models[mode], source[mode] = wam.WorldActionModel.from_checkpoint(path, device)[0], path
        else:
            torch.manual_seed(0)
            wcfg = train.model_configs(train.TrainConfig(mode=mode), vocab)[1]
            models[mode], source[mode] = wam.WorldActionModel(wcfg).to(device).eval(), "random init"
    return models, source


def latency(models, n=30, batch=1, compiled=False):
    """End to end (observation in, action chunk out) for `batch` environments at once.
    compiled: torch.compile each model's denoising step (the same computation, fused into
    fewer kernels; its compile time is not counted), put back to eager afterwards."""
    env = xarm_env.make_env("pick_place")
    obs, _ = env.reset(seed=xarm_env.EVAL_SEED_OFFSET)
    env.close()
    instruction = obs["instruction"]
    obs = {k: np.stack([obs[k]] * batch) for k in ("base", "wrist", "state")}
    on_cuda = next(next(iter(models.values())).parameters()).is_cuda
    sync = torch.cuda.synchronize if on_cuda else (lambda: None)
    if compiled:
        for model in models.values():
            model.denoise_step = torch.compile(model.denoise_step, dynamic=False)
    try:
        fns = {m: (lambda mdl: (lambda: mdl.predict_action_chunk(obs, instruction)))(mdl) for m, mdl in models.items()}
        res = {f"{m}_ms": v for m, v in measure_latency(fns, n=n, sync=sync).items()}
        # Where the time goes: o_t is encoded once per chunk (its K/V cached), then every
        # denoising step runs the branches' tokens through the joint layers.
        encode = {m: (lambda mdl, x: (lambda: mdl.encode_observation(*x)))(mdl, mdl.preprocess(obs, instruction))
                  for m, mdl in models.items()}
        steps = {m: mdl.cfg.denoise_steps for m, mdl in models.items()}
        for m, v in measure_latency(encode, n=n, sync=sync).items():
            res[f"{m}_obs_ms"] = v
            res[f"{m}_step_ms"] = (res[f"{m}_ms"] - v) / steps[m]
        if not compiled:  # FlopCounterMode does not see inside a compiled graph
            res.update({f"{m}_gflop": chunk_flops(fn) / 1e9 for m, fn in fns.items()})
            for m, fn in fns.items():  # torch operators launched from Python: each pays the per-call overhead
                res[f"{m}_step_ops"] = round((operator_calls(fn) - operator_calls(encode[m])) / steps[m], 1)
    finally:
        for model in models.values():
            model.__dict__.pop("denoise_step", None)  # the class's eager method again
    return res


def operator_calls(fn):
    """Top-level torch operators one call of fn dispatches (what per-operation overhead multiplies)."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        fn()
    return sum(1 for e in prof.events() if e.cpu_parent is None and e.name.startswith("aten::"))


def table5(a):
    """Table 5: per-chunk latency at batch 1 and at --batch (the evaluation's batch),
    eager (and compiled with --compile)."""
    res = {}
    models, source = latency_models(a.runs or None, a.device)
    for batch in sorted({1, a.batch}):
        for compiled in ((False, True) if a.compile else (False,)):
            key = f"b{batch}" + ("_compiled" if compiled else "")
            try:
                res[key] = latency(models, a.chunks, batch, compiled)
            except Exception as e:  # torch.compile needs a working C++ toolchain; the eager rows stand alone
                if not compiled:
                    raise
                print(f"warning: torch.compile failed ({type(e).__name__}: {str(e).splitlines()[0][:200]}); "
                      f"no compiled row", file=sys.stderr)
            else:
                for m in wam.MODES:
                    res[key][f"{m}_ms_per_env"] = res[key][f"{m}_ms"] / batch
    print(f"| setting ({a.device}) | fast ms | joint ms | lawa ms | LAWA/Joint (paper 0.571) | LAWA/Fast (paper 1.72) | "
          "ms per env (fast / joint / lawa) | per mode: o_t ms, ms and torch operators per denoising step |\n"
          "|---|---|---|---|---|---|---|---|")
    for key, r in res.items():
        r["lawa_joint"], r["lawa_fast"] = r["lawa_ms"] / r["joint_ms"], r["lawa_ms"] / r["fast_ms"]
        parts = "; ".join(f"{m} {r[m + '_obs_ms']:.1f}, {r[m + '_step_ms']:.2f}, {r.get(m + '_step_ops', 'compiled')}"
                          for m in wam.MODES)
        per_env = " / ".join(f"{r[m + '_ms_per_env']:.1f}" for m in wam.MODES)
        print(f"| {key} | {r['fast_ms']:.1f} | {r['joint_ms']:.1f} | {r['lawa_ms']:.1f} | {r['lawa_joint']:.3f} | "
              f"{r['lawa_fast']:.3f} | {per_env} | {parts} |")
        if "fast_gflop" in r:  # compute: hardware-independent, unlike the milliseconds
            print(f"| {key}: GFLOP per chunk | {r['fast_gflop']:.3f} | {r['joint_gflop']:.3f} | {r['lawa_gflop']:.3f} | "
                  f"{r['lawa_gflop'] / r['joint_gflop']:.3f} | {r['lawa_gflop'] / r['fast_gflop']:.3f} | | |")
    print("weights: " + ", ".join(f"{m} {s}" for m, s in source.items()))
    files.write_json(os.path.join(a.out, "latency.json"), res)
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description="Table 5: per-chunk latency of fast / joint / lawa.")
    p.add_argument("--runs", default="runs", help="directory holding <mode>/ckpt.pt ('' : random init)")
    p.add_argument("--chunks", type=int, default=30, help="timed chunks per mode")
    p.add_argument("--batch", type=int, default=batched.NUM_ENVS,
                   help="a second row at this batch size (default: the evaluation's)")
    p.add_argument("--compile", action="store_true", help="also time torch.compile'd denoising steps")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    if a.chunks < 1 or a.batch < 1:
        p.error(f"--chunks and --batch must be >= 1, got {a.chunks} and {a.batch}")
    if a.device != "cpu" and not torch.cuda.is_available():
        p.error(f"--device {a.device} asked for, but CUDA is not available")
    a.out = a.out or os.path.join(a.runs or "runs", "eval")
    os.makedirs(a.out, exist_ok=True)
    try:
        res = table5(a)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
