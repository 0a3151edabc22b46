"""The world action model (Method, "Latent Action as Intention", "Multi-model Joint Attention",
"Training Objective"; Eq. 3-4): video, latent-action and action experts, one masked joint attention.

  fast   Fast-WAM: trains video + action; at test time denoises actions only.
  joint  Joint-WAM: actions may see the future video; denoises video + actions.
  lawa   LAWA: trains video + latent + action; actions see the latent, not the video; denoises latent + action.

One sequence, four token groups; each expert has its own weights in every layer and
all tokens meet in one attention, masked by VISIBILITY (rows attend to columns):

    obs     o_t (base + wrist stems, 2 x 17), language, proprio   [video expert]
    video   noisy z_{t+1:t+H}, H/2 frames x 16 patches            [video expert]
    latent  noisy l_{t+1:t+H}, H/2 transitions x L tokens         [latent expert]
    action  noisy a_{t+1:t+H}, H tokens                           [action expert]

               columns:  obs  video  latent  action
    rows  obs             x
          video           x     x
          latent          x            x
          action          x    joint  lawa     x

o_t and z enter through encoders.py (stand-ins for the paper's frozen VAE and text encoder).
forward: each branch its own noise and flow time tau, Eq. (4)'s sum of Eq. (3); sample: o_t
encoded once (its K/V cached), the mode's branches Euler-integrated from tau = 1 (noise) to 0.
"""
import math
import os
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from encoders import ObservationStem, encode_frames, tokenize_instruction

MODES = ("fast", "joint", "lawa")
GROUPS = ("obs", "video", "latent", "action")
# Column groups each row group may attend to (Method, "Multi-model Joint Attention"): the
# modes differ only in what the actions read beside o_t and themselves.
VISIBILITY = {mode: {"obs": {"obs"}, "video": {"obs", "video"}, "latent": {"obs", "latent"},
                     "action": {"obs", "action"} | extra}
              for mode, extra in (("fast", set()), ("joint", {"video"}), ("lawa", {"latent"}))}
TRAIN_BRANCHES = {"fast": ("video", "action"), "joint": ("video", "action"), "lawa": ("video", "latent", "action")}
INFER_BRANCHES = {"fast": ("action",), "joint": ("video", "action"), "lawa": ("latent", "action")}
EXPERT_OF = {"obs": "video", "video": "video", "latent": "latent", "action": "action"}


def attention_mask(groups, mode):
    """Bool [S, S]: True where the row token may attend to the column token.
    `groups` names each token's group (obs / video / latent / action)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; choose from {', '.join(MODES)}")
    bad = set(groups) - set(GROUPS)
    if bad:
        raise ValueError(f"unknown token group(s) {sorted(bad)}; groups are {GROUPS}")
    vis = torch.tensor([[c in VISIBILITY[mode][r] for c in GROUPS] for r in GROUPS])
    g = torch.tensor([GROUPS.index(x) for x in groups])
    return vis[g][:, g]


@dataclass
class WAMConfig:
    """World action model; defaults sized for a 2-core CPU."""
    mode: str = "lawa"              # fast | joint | lawa
    image_size: int = 64            # camera frames are image_size^2 RGB
    video_pool: int = 2             # frozen encoder: average-pool by this factor ...
    video_patch: int = 8            # ... then patchify: (64/2/8)^2 = 16 tokens of 8*8*3 per frame
    horizon: int = 8                # H: actions per chunk (LAWA: the tokenizer's clip, 4 transitions x stride 2)
    video_stride: int = 2           # a future frame (and a latent transition) every 2 steps
    latent_tokens: int = 4          # L: tokenizer tokens per transition (the tokenizer's own)
    code_dim: int = 32              # d_q: tokenizer codebook width (the tokenizer's own)
    latent_target: str = "code"     # l: codebook embeddings (code, the paper) | projected pre-quantisation h_k (h)
    dim: int = 96                   # token width of every expert
    heads: int = 4                  # heads of the joint attention
    layers: int = 4                 # joint layers (each expert has a block per layer)
    stem_widths: tuple = (16, 32, 64)  # channels of the observation stem's stages (64 -> 32 -> 16 -> 8 px)
    video_share: float = 0.25       # share of a batch's rows with the video branch and its loss (Joint-WAM: all)
    state_dim: int = 17             # proprioception (measured and commanded pose, gripper, joints)
    use_proprio: bool = False       # the state as a token and adaLN context (the paper: "when available")
    action_dim: int = 5             # dx, dy, dz, dyaw, gripper
    tau_shift_video: float = 5.0    # flow-time shift s of the video branch in training (Fast-WAM uses 5)
    tau_shift_latent: float = 10.0  # ... of the latent branch (1 = uniform tau)
    tau_shift_action: float = 10.0  # ... of the action branch: near noise, where o_t must be read
    latent_lead: float = 0.0        # inference: tau_lat = max(0, (tau - lead) / (1 - lead)), the latent ahead
    lead_share: float = 0.0         # share of training rows whose tau_lat is tied to tau_act that way (lead_tau)
    lambda_video: float = 1.0       # Eq. (4) weights
    lambda_latent: float = 1.0
    lambda_action: float = 1.0
    denoise_steps: int = 10         # Euler steps at inference
    vocab: list = field(default_factory=list)  # instruction words (ids from 2; 0 = <null>, 1 = <unk>, unused)

    @property
    def video_frames(self):
        return self.horizon // self.video_stride

    @property
    def frame_tokens(self):
        return (self.image_size // self.video_pool // self.video_patch) ** 2

    @property
    def patch_dim(self):
        return self.video_patch ** 2 * 3


def shifted_tau(u, shift):
    """Flow time with shift s: tau = s u / (1 + (s - 1) u); tau = 1 is pure noise."""
    return shift * u / (1 + (shift - 1) * u)


def lead_tau(tau, lead):
    """The latent's flow time on the inference grid where it runs ahead of the action's
    (flow time tau): clean once tau reaches `lead`. lead = 0 is the identity."""
    if lead <= 0:
        return tau
    x = (tau - lead) / (1 - lead)
    return x.clamp(min=0) if torch.is_tensor(x) else max(0.0, x)


def timestep_embedding(tau, dim):
    half = dim // 2
    freqs = torch.exp(-math.log(10000) * torch.arange(half, device=tau.device) / half)
    args = 1000 * tau[:, None].float() * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], -1)


def modulate(x, shift, scale):
    return x * (1 + scale) + shift


class ExpertBlock(nn.Module):
    """One expert's share of a joint layer: its own norms, Q/K/V, output
    projection, MLP and adaLN-zero modulation from its conditioning."""

    def __init__(self, dim):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(approximate="tanh"), nn.Linear(4 * dim, dim))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        nn.init.zeros_(self.ada[1].weight), nn.init.zeros_(self.ada[1].bias)  # adaLN-zero: starts as identity


class JointLayer(nn.Module):
    def __init__(self, dim, heads, experts):
        super().__init__()
        self.heads = heads
        self.experts = nn.ModuleDict({e: ExpertBlock(dim) for e in experts})

    def forward(self, x, spans, conds, mask, cache=None, need_weights=False):
        """x (B, S, D); spans [(expert, start, end)] cover x; conds [(B, 1, D)] one per
        span; mask (S, S_cache + S); cache (k, v) of earlier tokens, (B, h, S_c, D/h)."""
        B, S, D = x.shape
        h = self.heads
        mods, qkv = [], []
        for (e, a, b), c in zip(spans, conds):
            blk = self.experts[e]
            m = blk.ada(c).chunk(6, -1)  # shift/scale/gate for attention and MLP, (B, 1, D) each
            mods.append(m)
            qkv.append(blk.qkv(modulate(blk.norm1(x[:, a:b]), m[0], m[1])))
        q, k, v = torch.cat(qkv, 1).view(B, S, 3, h, D // h).permute(2, 0, 3, 1, 4)  # (B, h, S, D/h)
        new_kv = (k, v)
        if cache is not None:
            k, v = torch.cat([cache[0], k], 2), torch.cat([cache[1], v], 2)
        if need_weights:
            logits = (q @ k.transpose(-1, -2)) / math.sqrt(D // h)
            weights = logits.masked_fill(~mask, float("-inf")).softmax(-1)        # (B, h, S, S_k)
            y = weights @ v
        else:
            weights = None
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        y = y.transpose(1, 2).reshape(B, S, D)
        out = []
        for (e, a, b), m in zip(spans, mods):
            blk = self.experts[e]
            xs = x[:, a:b] + m[2] * blk.proj(y[:, a:b])
            out.append(xs + m[5] * blk.mlp(modulate(blk.norm2(xs), m[3], m[4])))
        return torch.cat(out, 1), new_kv, weights


class FinalLayer(nn.Module):
    def __init__(self, dim, out_dim):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=False)
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(dim, 2 * dim))
        self.out = nn.Linear(dim, out_dim)
        for p in (self.ada[1].weight, self.ada[1].bias, self.out.weight, self.out.bias):
            nn.init.zeros_(p)

    def forward(self, x, cond):
        shift, scale = self.ada(cond).chunk(2, -1)
        return self.out(modulate(self.norm(x), shift, scale))


class WorldActionModel(nn.Module):
    def __init__(self, cfg: WAMConfig):
        super().__init__()
        if cfg.mode not in MODES:
            raise ValueError(f"unknown mode {cfg.mode!r}; choose from {', '.join(MODES)}")
        self.cfg = cfg
        D = cfg.dim
        self.experts = ("video", "latent", "action") if cfg.mode == "lawa" else ("video", "action")
        # Video expert inputs: frozen-encoder patches of o_t (obs) and z_{t+k} (video).
        self.video_in = nn.Linear(cfg.patch_dim, D)
        grid = int(math.isqrt(cfg.frame_tokens))
        self.video_obs_stem = nn.ModuleDict({c: ObservationStem(D, cfg.image_size, grid, cfg.stem_widths)
                                             for c in ("base", "wrist")})
        self.video_spatial_pos = nn.Parameter(torch.randn(1, cfg.frame_tokens, D) * 0.02)
        self.keypoint_emb = nn.Parameter(torch.randn(2, D) * 0.02)  # base, wrist keypoint tokens
        self.video_frame_emb = nn.Parameter(torch.randn(2 + cfg.video_frames, D) * 0.02)  # base, wrist, futures
        self.video_out = FinalLayer(D, cfg.patch_dim)
        # Context: language (bag of words) and proprioception, as obs tokens and adaLN context.
        self.word_emb = nn.Embedding(len(cfg.vocab) + 2, D)
        self.proprio_in = nn.Linear(cfg.state_dim, D)
        self.null_proprio = nn.Parameter(torch.zeros(D))
        self.context_mlp = nn.Sequential(nn.Linear(D, D), nn.SiLU(), nn.Linear(D, D))
        self.time_mlp = nn.ModuleDict({e: nn.Sequential(nn.Linear(D, D), nn.SiLU(), nn.Linear(D, D))
                                       for e in self.experts})
        if cfg.mode == "lawa":
            n_lat = cfg.video_frames * cfg.latent_tokens
            self.latent_in = nn.Linear(cfg.code_dim, D)
            self.latent_pos = nn.Parameter(torch.randn(1, n_lat, D) * 0.02)
            self.latent_out = FinalLayer(D, cfg.code_dim)
        self.action_in = nn.Linear(cfg.action_dim, D)
        self.action_pos = nn.Parameter(torch.randn(1, cfg.horizon, D) * 0.02)
        self.action_out = FinalLayer(D, cfg.action_dim)
        self.layers = nn.ModuleList(JointLayer(D, cfg.heads, self.experts) for _ in range(cfg.layers))
        # Normalisation statistics, filled from the data by train.py.
        self.register_buffer("state_mean", torch.zeros(cfg.state_dim))
        self.register_buffer("state_std", torch.ones(cfg.state_dim))
        self.register_buffer("latent_mean", torch.zeros(cfg.code_dim))
        self.register_buffer("latent_std", torch.ones(cfg.code_dim))
        self._word_index = {w: i + 2 for i, w in enumerate(cfg.vocab)}
        self._mask_cache = {}

    @classmethod
    def from_checkpoint(cls, path, device="cpu"):
        """A trained policy (its EMA weights, in eval mode) from train.py's runs/<mode>/ckpt.pt,
        and the checkpoint's other entries (done, the tokenizer it trained on, its parents)."""
        if not os.path.exists(path):
            raise FileNotFoundError(f"checkpoint not found: {path}")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            model = cls(WAMConfig(**state["config"]))
            model.load_state_dict(state.get("ema", state["model"]))
        except Exception as e:  # unreadable, or made by another version of this code
            raise ValueError(f"checkpoint {path} is corrupt, unreadable or not of this code's WAM config: "
                             f"{(str(e).strip().splitlines() or [type(e).__name__])[0][:200]}") from None
        return model.to(device).eval(), {k: v for k, v in state.items() if k not in ("model", "ema", "optimizer")}

    # ------------------------------------------------------------------ inputs
    def words(self, instructions):
        """Instructions (list of str or None) -> padded word ids (B, W); 0 pads. A word
        outside the training vocabulary has no trained embedding (its row would stay at
        its random init), so it is dropped: a paraphrase counts by its known words."""
        ids = [[self._word_index[w] for w in tokenize_instruction(s) if w in self._word_index] if s else []
               for s in instructions]
        W = max(1, max(len(i) for i in ids))
        return torch.tensor([i + [0] * (W - len(i)) for i in ids], dtype=torch.long)

    def observation_tokens(self, images, words, state):
        """images {camera: (B, 3, H, W) in [0,1]} (base required, wrist optional);
        words (B, W) ids; state (B, 17) or None. Returns obs tokens (B, S_obs, D)
        and the context vector (B, D) that every expert's adaLN also receives."""
        emb = self.word_emb(words)                                                     # (B, W, D)
        present = (words > 0).float().unsqueeze(-1)
        lang = (emb * present).sum(1) / present.sum(1).clamp(min=1)                    # (B, D)
        lang = torch.where(present.sum(1) > 0, lang, self.word_emb.weight[0].expand_as(lang))
        toks, keypoints = [], []
        for i, cam in enumerate(("base", "wrist")):
            if images.get(cam) is None:
                continue
            grid, kp = self.video_obs_stem[cam](images[cam], lang)
            toks.append(grid + self.video_spatial_pos + self.video_frame_emb[i])  # (B, 16, D)
            keypoints.append(kp + self.keypoint_emb[i])                          # (B, 1, D)
        toks += keypoints  # after the grids, so the base camera's grid is obs tokens 0-15
        if state is None or not self.cfg.use_proprio:
            prop = self.null_proprio.expand(words.shape[0], -1)
        else:
            prop = self.proprio_in((state - self.state_mean) / self.state_std)
        toks += [lang[:, None], prop[:, None]]
        return torch.cat(toks, 1), self.context_mlp(lang + prop)

    def branch_tokens(self, branch, y):
        if branch == "video":   # y (B, F, N, P)
            B, Fv, N, _ = y.shape
            x = self.video_in(y) + self.video_spatial_pos[:, None] + self.video_frame_emb[2:2 + Fv, None]
            return x.reshape(B, Fv * N, -1)
        if branch == "latent":  # y (B, F*L, d_q)
            return self.latent_in(y) + self.latent_pos
        return self.action_in(y) + self.action_pos  # (B, H, A)

    def branch_output(self, branch, x, cond):
        out = {"video": self.video_out, "latent": getattr(self, "latent_out", None), "action": self.action_out}
        v = out[branch](x, cond)
        if branch == "video":
            return v.view(v.shape[0], self.cfg.video_frames, self.cfg.frame_tokens, -1)
        return v

    # ------------------------------------------------------------- the network
    def run(self, segments, ctx, taus, cache=None, need_weights=False):
        """segments [(group, tokens (B, n, D))] in GROUPS order. With `cache` (from
        encode_observation) the obs group is not in `segments`: its per-layer K/V are
        reused. Returns output tokens and conditioning per group, the per-layer K/V
        and the last layer's attention weights (if asked)."""
        ends = np.cumsum([x.shape[1] for _, x in segments]).tolist()
        spans = [(g, b - x.shape[1], b) for (g, x), b in zip(segments, ends)]  # (group, start, end)
        x = torch.cat([t for _, t in segments], 1)
        # adaLN conditioning per group: its expert embeds its tau (0: the clean obs), plus the context.
        zero = torch.zeros(ctx.shape[0], device=ctx.device)
        conds = {g: (self.time_mlp[EXPERT_OF[g]](timestep_embedding(taus.get(g, zero), self.cfg.dim)) + ctx)[:, None]
                 for g, _, _ in spans}                                                 # {group: (B, 1, D)}
        n_obs = 0 if cache is None else cache["n_obs"]
        mask = self._mask(n_obs, tuple((g, b - a) for g, a, b in spans)).to(x.device)
        expert_spans = [(EXPERT_OF[g], a, b) for g, a, b in spans]
        span_conds = [conds[g] for g, _, _ in spans]
        new_cache, weights = [], None
        for i, layer in enumerate(self.layers):
            kv = None if cache is None else cache["kv"][i]
            x, layer_kv, w = layer(x, expert_spans, span_conds, mask, kv, need_weights and i == len(self.layers) - 1)
            new_cache.append(layer_kv)
            weights = w if w is not None else weights
        out = {g: x[:, a:b] for g, a, b in spans}
        return out, conds, new_cache, weights

    def _mask(self, n_obs, sizes):
        """attention_mask rows for the tokens in `sizes`, columns for cached obs + them."""
        key = (n_obs, sizes)
        if key not in self._mask_cache:
            groups = ["obs"] * n_obs + [g for g, n in sizes for _ in range(n)]
            self._mask_cache[key] = attention_mask(groups, self.cfg.mode)[n_obs:]
        return self._mask_cache[key]

    # ------------------------------------------------------------------ training
    def forward(self, batch):
        """Flow-matching loss, Eq. (3)-(4). batch: base, wrist (B,3,H,W) in [0,1];
        words (B,W); state (B,17); future (B,F,3,H,W) base-camera frames; action
        (B,H,A); latent (B,F,L,d_q) (lawa); *_valid masks for padded targets.
        Missing targets (e.g. no actions in video pre-training) skip that branch."""
        cfg = self.cfg
        images = {"base": batch["base"], "wrist": batch.get("wrist")}
        obs, ctx = self.observation_tokens(images, batch["words"], batch.get("state"))
        B = obs.shape[0]
        targets, valid = {}, {}
        if batch.get("future") is not None:
            targets["video"] = encode_frames(batch["future"], cfg)                     # (B, F, N, P)
            valid["video"] = batch["future_valid"].float()[:, :, None, None]
        if "latent" in self.experts and batch.get("latent") is not None:
            lat = (batch["latent"] - self.latent_mean) / self.latent_std
            targets["latent"] = lat.flatten(1, 2)                                      # (B, F*L, d_q)
            valid["latent"] = batch["latent_valid"].float().repeat_interleave(cfg.latent_tokens, 1)[..., None]
        if batch.get("action") is not None:
            targets["action"] = batch["action"]
            valid["action"] = batch["action_valid"].float()[..., None]
        # A video branch with zero weight (--lambda-video 0) is skipped where no other
        # branch reads it (all but Joint-WAM): the same loss, at half the cost.
        skip = {"video"} if cfg.lambda_video == 0 and cfg.mode != "joint" else set()
        branches = [b for b in GROUPS[1:] if b in targets and b in TRAIN_BRANCHES[cfg.mode] and b not in skip]
        # The video branch rides on the first n_video rows only where no other branch reads
        # it: its loss is the same expectation, and the other rows are 64 tokens shorter.
        n_video = B if cfg.mode == "joint" or cfg.video_share >= 1 else max(1, round(cfg.video_share * B))
        rows = {b: n_video if b == "video" else B for b in branches}
        noisy, taus, noise = {}, {}, {}
        shifts = {"video": cfg.tau_shift_video, "latent": cfg.tau_shift_latent, "action": cfg.tau_shift_action}
        for b in branches:  # independent noise and flow time per branch
            y = targets[b] = targets[b][:rows[b]]
            valid[b] = valid[b][:rows[b]]
            noise[b] = torch.randn_like(y)
            taus[b] = shifted_tau(torch.rand(rows[b], device=y.device), shifts[b])
        if cfg.lead_share > 0 and "latent" in taus and "action" in taus:
            # Rows on the inference grid: the latent as far ahead of the action as sampling has it.
            tied = torch.rand(B, device=obs.device) < cfg.lead_share
            taus["latent"] = torch.where(tied, lead_tau(taus["action"], cfg.latent_lead), taus["latent"])
        for b in branches:
            t = taus[b].view(-1, *([1] * (targets[b].ndim - 1)))
            noisy[b] = self.branch_tokens(b, (1 - t) * targets[b] + t * noise[b])     # y_tau = (1-tau) y + tau eps
        outs = {b: [] for b in branches}
        for lo, hi in ((0, n_video), (n_video, B)):  # rows with the video branch, then rows without
            if hi == lo:
                continue
            here = [b for b in branches if rows[b] > lo]
            segs = [("obs", obs[lo:hi])] + [(b, noisy[b][lo:hi]) for b in here]
            out, conds, _, _ = self.run(segs, ctx[lo:hi], {b: taus[b][lo:hi] for b in here})
            for b in here:
                outs[b].append(self.branch_output(b, out[b], conds[b]))
        losses, total = {}, 0.0
        lam = {"video": cfg.lambda_video, "latent": cfg.lambda_latent, "action": cfg.lambda_action}
        for b in branches:
            v_hat = torch.cat(outs[b])
            v = noise[b] - targets[b]                                                  # v = eps - y
            w = valid[b].expand_as(v)
            losses[b] = ((v_hat - v) ** 2 * w).sum() / w.sum().clamp(min=1)            # Eq. (3), w(tau) = 1
            total = total + lam[b] * losses[b]                                         # Eq. (4)
        return total, {f"loss_{b}": float(l.detach()) for b, l in losses.items()}

    # ----------------------------------------------------------------- inference
    @torch.no_grad()
    def encode_observation(self, images, words, state):
        """Encode o_t once: the obs tokens' per-layer K/V, reused at every denoising step."""
        obs, ctx = self.observation_tokens(images, words, state)
        _, _, kv, _ = self.run([("obs", obs)], ctx, {})
        return {"kv": kv, "n_obs": obs.shape[1], "ctx": ctx, "inputs": (images, words, state)}

    @torch.no_grad()
    def sample(self, images, words, state, generator=None, steps=None, need_weights=False, use_cache=True,
               latent_view=None):
        """Euler-integrate the branches this mode denoises at inference from tau = 1 to 0,
        o_t encoded once (its K/V cached). generator: one torch.Generator for the batch, or
        one per row, so that a row's noise does not depend on which rows share its batch.
        latent_view(i, y, tau) -> (y, tau): what the model is shown in place of the latent
        state y (B, F*L, d_q) at flow time tau (a float) at step i: Table 3's interventions
        (evaluate.py); None shows the imagined latent itself.
        Returns {branch: clean sample}, plus the last step's attention if asked."""
        cfg = self.cfg
        steps = steps or cfg.denoise_steps
        cache = self.encode_observation(images, words, state)
        B, dev = cache["ctx"].shape[0], cache["ctx"].device
        shapes = {"video": (B, cfg.video_frames, cfg.frame_tokens, cfg.patch_dim),
                  "latent": (B, cfg.video_frames * cfg.latent_tokens, cfg.code_dim),
                  "action": (B, cfg.horizon, cfg.action_dim)}
        branches = INFER_BRANCHES[cfg.mode]
        if latent_view is not None and "latent" not in branches:
            raise ValueError(f"a latent view needs a mode with a latent expert, not {cfg.mode!r}")
        y = {b: gaussian(shapes[b], generator, dev) for b in branches}                # y_1 = eps

        def flow_time(b, i):  # one loop over the action's t = 1 - i/steps; the latent's runs ahead
            t = 1.0 - i / steps
            return lead_tau(t, cfg.latent_lead) if b == "latent" else t

        def dt(b, i):
            return flow_time(b, i) - flow_time(b, i + 1) if b == "latent" and cfg.latent_lead else 1.0 / steps

        weights = None
        for i in range(steps):
            shown, tau = dict(y), {b: flow_time(b, i) for b in branches}
            if latent_view is not None:
                shown["latent"], tau["latent"] = latent_view(i, y["latent"], tau["latent"])
            last = need_weights and i == steps - 1
            v, w = self.denoise_step(shown, cache, {b: torch.full((B,), t, device=dev) for b, t in tau.items()},
                                     use_cache, last)
            weights = w if last else weights
            y = {b: y[b] - dt(b, i) * v[b] for b in branches}                          # Euler: dtau = -dt
        result = dict(y)
        if "latent" in result:  # back to codebook units; no nearest-code projection
            result["latent"] = (result["latent"] * self.latent_std + self.latent_mean).view(
                B, cfg.video_frames, cfg.latent_tokens, cfg.code_dim)
        if need_weights:
            result["attention"] = weights
            result["n_obs"] = cache["n_obs"]
        return result

    def denoise_step(self, y, cache, tau, use_cache=True, need_weights=False):
        """The velocities v_hat of the noisy branches y {branch: y_tau} at flow time tau (B,),
        or per branch {branch: tau_m} (B,) as in training, given encode_observation's cache;
        and the last layer's attention if asked."""
        segments = [(b, self.branch_tokens(b, x)) for b, x in y.items()]
        taus = dict(tau) if isinstance(tau, dict) else {b: tau for b in y}
        if use_cache:
            out, conds, _, w = self.run(segments, cache["ctx"], taus, cache=cache, need_weights=need_weights)
        else:  # o_t re-encoded from the images and run with the rest: what the cache must equal
            obs, ctx = self.observation_tokens(*cache["inputs"])
            out, conds, _, w = self.run([("obs", obs)] + segments, ctx, taus, need_weights=need_weights)
        return {b: self.branch_output(b, out[b], conds[b]) for b in y}, w

    def preprocess(self, obs, instruction):
        """Env observation(s) -> model inputs. obs: dict with base, wrist uint8
        (H,W,3) or (B,H,W,3) and state (17,) or (B,17)."""
        dev = self.state_mean.device
        img = {}
        for cam in ("base", "wrist"):
            x = torch.as_tensor(np.asarray(obs[cam]))
            if x.ndim == 3:
                x = x[None]
            if x.ndim != 4 or x.shape[-1] != 3 or x.shape[1] != self.cfg.image_size:
                raise ValueError(f"obs[{cam!r}] must be uint8 (H, W, 3) at {self.cfg.image_size}px, "
                                 f"got {tuple(x.shape)}")
            img[cam] = x.permute(0, 3, 1, 2).float().div(255).to(dev)
        state = torch.as_tensor(np.asarray(obs["state"]), dtype=torch.float32).reshape(-1, self.cfg.state_dim)
        instructions = [instruction] * state.shape[0] if isinstance(instruction, str) else list(instruction)
        return img, self.words(instructions).to(dev), state.to(dev)

    @torch.no_grad()
    def predict_action_chunk(self, obs, instruction, return_all=False, **kw):
        """Observation in, action chunk (B, H, A) out (numpy, clipped to [-1, 1])."""
        images, words, state = self.preprocess(obs, instruction)
        out = self.sample(images, words, state, **kw)
        actions = out["action"].clamp(-1, 1).cpu().numpy()
        return (actions, out) if return_all else actions


def gaussian(shape, generator=None, device="cpu"):
    """Standard normal noise of `shape`; with a list of generators, row i is drawn from
    generator i (the same values a batch of one would draw from it)."""
    if isinstance(generator, (list, tuple)):
        if len(generator) != shape[0]:
            raise ValueError(f"{len(generator)} generators for a batch of {shape[0]}")
        return torch.stack([torch.randn(shape[1:], generator=g, device=device) for g in generator])
    return torch.randn(shape, generator=generator, device=device)
