"""Does LAWA's action expert use its latent intention? An open-loop diagnostic beside
Table 3 (Experiments, "Inference-time latent-action perturbation").

  python experiments/latent_use.py --runs runs          # 1-2 min (LAWA alone) to 3-4 min (all three modes)

Table 3 perturbs the latents during whole rollouts, where a success rate hides how
much the actions moved. Here the expert replays held-out layouts (seeds from
EVAL_SEED_OFFSET + 7000, with the demos' action noise), and each policy's first
chunk at every third step is compared with the expert's next H actions (mean squared
error of dx, dy, dz, averaged over --samples draws of the flow noise). LAWA's action
expert is run through wam.sample with four model-visible latent states:

  imagined   the paper's inference: latents and actions denoised together
  oracle     the frozen tokenizer's latents of the true future clip, given clean at
             tau = 0, as Table 3's oracle row gives them (what a perfect intention buys)
  shuffled   the oracle latents of another sample of the batch, clean (a wrong intention)
  noise      pure noise shown at tau = 1 (no intention: how the action expert does alone)

If `oracle` is far below `noise`, the intention carries information the actions use;
if `imagined` sits at `noise`, the imagined latents add nothing. Fast-WAM and
Joint-WAM (where present) give the yardstick of the same samples. How well the latent
expert foresees the future: `code_imagined`, the share of imagined tokens whose
nearest code is the true future's, beside `code_majority` (each token position's most
common code, which needs no o_t) and `code_shuffled` (another sample's codes: chance).

The flow-matching losses per flow-time bin (Eq. (3), on the same held-out samples)
say where along tau the intention is learned and used: `latent` at tau_lat = tau_act =
tau (as inference runs them), and the action loss at tau_act = tau with the true
latents noised to the same tau (`action`), given clean (`action_clean`, tau_lat = 0)
and replaced by pure noise (`action_noise`, tau_lat = 1). Where `action_clean` is
no lower than `action_noise`, the action expert has not learned to read latents.
"""
import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import data  # noqa: E402  (after the path: run as python experiments/latent_use.py)
import evaluate  # noqa: E402
import experts  # noqa: E402
import files  # noqa: E402
import tokenizer as tok  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402

VARIANTS = ("imagined", "oracle", "shuffled", "noise")
FIRST_SEED = xarm_env.EVAL_SEED_OFFSET + 7000  # held-out layouts, apart from evaluate.py's first seeds


def expert_samples(task, episodes, horizon, every=3, noise=0.1):
    """Expert episodes on held-out layouts -> one episode dict per layout, and the
    (episode, t) pairs whose next `horizon` actions exist."""
    env = xarm_env.make_env(task)
    eps, picks = [], []
    for i in range(episodes):
        ok, _, fr = experts.run_expert(env, FIRST_SEED + i, noise=noise, record=True)
        eps.append(experts.episode_record(fr, task, env.instruction, i, FIRST_SEED + i, ok))
        picks += [(len(eps) - 1, t) for t in range(0, len(fr["action"]) - horizon + 1, every)]
    env.close()
    return eps, picks


@torch.no_grad()
def lawa_actions(model, inputs, variant, latent, generator):
    """LAWA's sampled action chunk (B, H, A) through wam.sample with the given
    model-visible latent state, and the imagined latents (B, F*L, d_q, normalised) for
    `imagined`. inputs: (images, words, state); latent (B, F*L, d_q), normalised: the
    true latents (oracle), another sample's (shuffled), or N(0, 1) noise (noise)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    cfg = model.cfg
    units = lambda y: (y * model.latent_std + model.latent_mean).view(-1, cfg.video_frames, cfg.latent_tokens,
                                                                       cfg.code_dim)  # normalised -> codebook
    if variant == "imagined":
        out = model.sample(*inputs, generator=generator)
        return out["action"], ((out["latent"] - model.latent_mean) / model.latent_std).flatten(1, 2)
    given = evaluate.given_view(model, units(latent), 1.0 if variant == "noise" else 0.0)  # noise: shown as such (tau = 1)
    return model.sample(*inputs, generator=generator, latent_view=given)["action"], None


TAU_BINS = (0.1, 0.3, 0.5, 0.7, 0.9)  # flow times at which tau_bin_losses evaluates Eq. (3)


@torch.no_grad()
def tau_bin_losses(model, cache, latent, action, generator):
    """{tau: {latent, action, action_clean, action_noise}}: Eq. (3)'s mean squared
    velocity error per branch at fixed flow times. latent: the normalised true
    latents (B, F*L, d_q); action: the expert's chunks (B, H, A)."""
    B, out = latent.shape[0], {}
    mse = lambda v, target: float(((v - target) ** 2).mean())
    for tau in TAU_BINS:
        eps_l = torch.randn(latent.shape, generator=generator)
        eps_a = torch.randn(action.shape, generator=generator)
        y_l, y_a = (1 - tau) * latent + tau * eps_l, (1 - tau) * action + tau * eps_a  # y_tau, Eq. (3)
        t = torch.full((B,), tau)
        v = model.denoise_step({"latent": y_l, "action": y_a}, cache, {"latent": t, "action": t})[0]
        row = {"latent": mse(v["latent"], eps_l - latent), "action": mse(v["action"], eps_a - action)}
        for name, y, t_l in (("action_clean", latent, torch.zeros(B)), ("action_noise", eps_l, torch.ones(B))):
            v = model.denoise_step({"latent": y, "action": y_a}, cache, {"latent": t_l, "action": t})[0]
            row[name] = mse(v["action"], eps_a - action)
        out[tau] = row
    return out


def batch_inputs(model, eps, picks):
    """Model inputs (through the policy's own preprocess) and the expert's next chunk
    for the (episode, t) pairs."""
    obs = {k: np.stack([eps[e][f"observation.{key}"][t] for e, t in picks])
           for k, key in (("base", "images.base"), ("wrist", "images.wrist"), ("state", "state"))}
    images, words, state = model.preprocess(obs, [str(eps[e]["language_instruction"][0]) for e, _ in picks])
    H = model.cfg.horizon
    target = torch.as_tensor(np.stack([eps[e]["action"][t:t + H] for e, t in picks])).float()
    return images, words, state, target


def chunk_error(actions, target):
    """Mean squared error of the translation part (dx, dy, dz) of the chunk."""
    return float(((actions.clamp(-1, 1) - target)[..., :3] ** 2).mean())


def nearest_codes(model, tokenizer, latents):
    """Normalised latents (B, F*L, d_q) -> their nearest codebook entries (B, F*L)."""
    return tokenizer.nsvq.nearest(latents * model.latent_std + model.latent_mean)


def code_accuracy(model, tokenizer, latents, codes, tokens=None):
    """Share of latent tokens (normalised, (B, F*L, d_q)) whose nearest codebook entry
    is the true future's code (codes (B, F*L)); of the first `tokens` positions only if given."""
    hit = nearest_codes(model, tokenizer, latents) == codes
    return float(hit[:, :tokens].float().mean())


def cosine(model, a, b):
    """Mean cosine, token by token in the tokenizer's units, of two normalised latent states
    (B, F*L, d_q): how near an imagined latent is to the true one, whatever the target kind."""
    units = lambda y: y * model.latent_std + model.latent_mean
    return float(torch.nn.functional.cosine_similarity(units(a), units(b), dim=-1).mean())


def majority_accuracy(codes):
    """The code accuracy of always naming each token position's most common code: (B, F*L) -> float."""
    return float(np.mean([np.bincount(c).max() / len(c) for c in codes.T.numpy()]))


def latent_use(runs, tasks, episodes, samples=3, tokenizer_ckpt="", expert_noise=0.1):
    """{task: {row: error}} for every policy under `runs` and LAWA's variants."""
    policies = {m: wam.WorldActionModel.from_checkpoint(os.path.join(runs, m, "ckpt.pt")) for m in wam.MODES
                if os.path.exists(os.path.join(runs, m, "ckpt.pt"))}
    if "lawa" not in policies:
        raise FileNotFoundError(f"no LAWA policy at {os.path.join(runs, 'lawa', 'ckpt.pt')}: "
                                f"train one with python train.py --mode lawa --runs {runs}")
    lawa, state = policies["lawa"]
    tokenizer = tok.LatentActionTokenizer.from_checkpoint(
        tokenizer_ckpt or evaluate.policy_tokenizer(os.path.join(runs, "lawa", "ckpt.pt"), state))
    res = {}
    for task in tasks:
        eps, picks = expert_samples(task, episodes, lawa.cfg.horizon, noise=expert_noise)
        lat = data.latent_targets(tokenizer, eps, lawa.cfg)                           # [(T, F, L, d_q)]
        images, words, st, target = batch_inputs(lawa, eps, picks)
        oracle = torch.as_tensor(np.stack([lat[e][t] for e, t in picks])).float()
        oracle = ((oracle - lawa.latent_mean) / lawa.latent_std).flatten(1, 2)          # (B, F*L, d_q)
        shuffled = oracle[torch.randperm(len(picks), generator=torch.Generator().manual_seed(0))]
        codes = nearest_codes(lawa, tokenizer, oracle)                                 # the true future's, (B, F*L)
        row = {"samples": len(picks)}
        for mode, (model, _) in policies.items():
            if mode == "lawa":
                continue
            x = batch_inputs(model, eps, picks)[:3]
            row[mode] = float(np.mean([chunk_error(model.sample(*x, generator=torch.Generator().manual_seed(k))
                                                   ["action"], target) for k in range(samples)]))
        for v in VARIANTS:
            errs, accs, firsts, cosines = [], [], [], []
            for k in range(samples):
                given = {"shuffled": shuffled, "noise": torch.randn(oracle.shape, generator=torch.Generator().manual_seed(
                    1000 + k))}.get(v, oracle)
                act, lat_hat = lawa_actions(lawa, (images, words, st), v, given, torch.Generator().manual_seed(k))
                errs.append(chunk_error(act, target))
                if v == "imagined":
                    cosines.append(cosine(lawa, lat_hat, oracle))
                    accs.append(code_accuracy(lawa, tokenizer, lat_hat, codes))
                    firsts.append(code_accuracy(lawa, tokenizer, lat_hat, codes, lawa.cfg.latent_tokens))
            row[f"lawa_{v}"] = float(np.mean(errs))
            if accs:
                row["code_imagined"] = float(np.mean(accs))
                row["code_imagined_first"] = float(np.mean(firsts))
                row["cos_imagined"] = float(np.mean(cosines))
        # Yardsticks of the code accuracy: another sample's true codes (chance), and the
        # most common code of each token position (what a latent expert ignoring o_t can reach).
        row["code_shuffled"] = code_accuracy(lawa, tokenizer, shuffled, codes)
        row["code_majority"] = majority_accuracy(codes)
        row["cos_shuffled"] = cosine(lawa, shuffled, oracle)
        full = torch.as_tensor(np.stack([eps[e]["action"][t:t + lawa.cfg.horizon] for e, t in picks])).float()
        cache = lawa.encode_observation(images, words, st)
        row["tau_bins"] = tau_bin_losses(lawa, cache, oracle, full, torch.Generator().manual_seed(0))
        res[task] = row
        print(task, {k: round(x, 4) for k, x in row.items() if k != "tau_bins"}, file=sys.stderr, flush=True)
    return res


def markdown(res):
    cols = [c for c in next(iter(res.values())) if c not in ("samples", "tau_bins")]
    lines = ["| task | samples | " + " | ".join(cols) + " |", "|---" * (len(cols) + 2) + "|"]
    for task, row in res.items():
        lines.append(f"| {task} | {row['samples']} | " + " | ".join(f"{row[c]:.4f}" for c in cols) + " |")
    return "\n".join(lines) + ("\n\nlawa_*, fast, joint: MSE of the chunk's dx, dy, dz against the expert's next "
                               "actions (held-out layouts). code_imagined: share of imagined latent tokens whose "
                               "nearest code is the true future's (_first: of the next transition's tokens only); code_shuffled: the same for another sample's "
                               "true codes (chance); code_majority: always each token position's most common "
                               "code; cos_imagined / cos_shuffled: mean cosine of the imagined (another sample's true) latents to "
                               "the true ones, token by token.\n") + tau_markdown(res)


def tau_markdown(res):
    """The tau-bin losses, averaged over tasks (each task weighted equally)."""
    keys = ("latent", "action", "action_clean", "action_noise")
    lines = ["\n| tau | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for tau in TAU_BINS:
        vals = [np.mean([row["tau_bins"][tau][k] for row in res.values()]) for k in keys]
        lines.append(f"| {tau:.1f} | " + " | ".join(f"{v:.4f}" for v in vals) + " |")
    return "\n".join(lines) + ("\n\nEq. (3)'s velocity error per flow time, mean over tasks: latent and action at "
                               "tau_lat = tau_act = tau; action_clean: the true latents given clean; action_noise: "
                               "pure noise in their place.\n")


def main(argv=None):
    p = argparse.ArgumentParser(description="Open-loop check of how much LAWA's actions use its latent intention.")
    p.add_argument("--runs", default="runs", help="directory holding runs/<mode>/ckpt.pt")
    p.add_argument("--tasks", default=",".join(xarm_env.TASKS), help="comma-separated tasks")
    p.add_argument("--episodes", type=int, default=6, help="held-out expert episodes per task")
    p.add_argument("--samples", type=int, default=3, help="draws of the flow noise per chunk")
    p.add_argument("--tokenizer-ckpt", default="", help="tokenizer for the oracle (default: the one LAWA trained with)")
    p.add_argument("--expert-noise", type=float, default=0.1,
                   help="the replayed expert's action noise (0.1: the demos'; 0: a deterministic future, "
                        "so the true latents say nothing o_t does not)")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    a = p.parse_args(argv)
    try:
        tasks = xarm_env.parse_tasks(a.tasks)
    except ValueError as e:
        p.error(str(e))
    if a.episodes < 1 or a.samples < 1:
        p.error("--episodes and --samples must be >= 1")
    if not 0 <= a.expert_noise < 1:
        p.error(f"--expert-noise must be in [0, 1), got {a.expert_noise}")
    try:
        res = latent_use(a.runs, tasks, a.episodes, a.samples, a.tokenizer_ckpt, a.expert_noise)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "latent_use.json"), res)
    files.write_text(os.path.join(out, "latent_use.md"), markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
