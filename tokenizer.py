"""The latent action tokenizer (Method, "Latent Action Tokenizer",
"Manipulation-centric Auxiliary Supervision", "Action-free Egocentric
Pre-training", and the tokenizer loss of "Training Objective", Eq. (1)-(2)).

    o_{t:t+H} --PatchEncoder--> patch tokens P_k          (B, T, N, D)
              --SpatioTemporal--> F_k   (non-causal, factorised space/time)
    F_k - F_{k-1} --compress--> h_k     (B, T-1, L, d_q)
    h_k --NSVQ against codebook C (Eq. 1)--> l_k
    (P_{k-1}, l_k) --ForwardDecoder--> o_k         (causal: never sees o_k)
    (detached decoder tokens, l_k) --MaskDecoder--> manipulator / hand mask

clips.py turns robot demos, egocentric clips and folders of real video into its
training clips (speed alignment, source rebalancing).
"""
import math
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclass
class TokenizerConfig:
    """Latent action tokenizer; defaults sized for a 2-core CPU."""
    image_size: int = 64            # input frames are image_size^2 RGB
    patch: int = 8                  # ViT patch size: N = (image_size/patch)^2 patch tokens
    dim: int = 64                   # width d of encoder / decoder tokens
    heads: int = 4                  # attention heads everywhere
    encoder_layers: int = 1         # patch-encoder (DINOv2-shaped ViT) blocks
    st_layers: int = 1              # factorised spatio-temporal blocks
    decoder_layers: int = 2         # forward-decoder blocks
    latent_tokens: int = 4          # L: compressed tokens per transition
    code_dim: int = 32              # d_q: codebook entry width
    codebook_size: int = 64         # K: codebook entries (the paper gives none; at a 20% robot share 8 codes
                                    # kept 0.32 of the robot's motion in the action probe, 64 kept 0.46, and
                                    # only with 64 did corrupting LAWA's latents cost it success, Table 3)
    clip_frames: int = 5            # H+1 frames per clip (H transitions)
    robot_stride: int = 2           # frame stride of robot clips (10 Hz -> 5 Hz transitions)
    encoder: str = "vit"            # vit (trained with the tokenizer) | dinov2 (frozen, local torch.hub)
    dinov2_dir: str = ""            # local torch.hub directory holding DINOv2 (with --encoder dinov2)
    aux: str = "mask"               # auxiliary head: mask | flow | none (Table 6)
    perceptual: str = "ssim"        # perceptual term: ssim (no weights needed) | lpips (needs `lpips`)
    lambda_perc: float = 0.5        # Eq. (2) weight of L_perc
    lambda_mse: float = 10.0        # weight of an added squared error (under L1 alone "no change" wins)
    lambda_mask: float = 1.0        # Eq. (2) weight of L_mask (or of the flow loss)
    aux_grad: float = 0.0           # share of the aux loss's gradient reaching the latent (paper: 1;
                                    # at a 20% robot share, 1 collapsed the robot transitions' codes)
    refresh_every: int = 100        # steps between dead-code refreshes (runs through training)
    refresh_threshold: float = 0.015  # a code whose usage share falls below this is refreshed
    l2_codes: bool = True           # quantise on the unit sphere (cosine distance); see NSVQ
    mask_dim: int = 64              # width of the SAM-style mask decoder


def frames_to_float(frames):
    """Camera frames as stored, uint8 (..., H, W, 3), as the models read them: float
    (..., 3, H, W) in [0, 1]."""
    x = torch.as_tensor(np.asarray(frames))
    return x.movedim(-1, -3).float() / 255


# ---- Building blocks ------------------------------------------------------------------------------
class Attention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.q, self.kv, self.out = nn.Linear(dim, dim), nn.Linear(dim, 2 * dim), nn.Linear(dim, dim)

    def forward(self, x, context=None):  # x (B, S, D), context (B, S', D)
        B, S, D = x.shape
        context = x if context is None else context
        q = self.q(x).view(B, S, self.heads, -1).transpose(1, 2)            # (B, h, S, D/h)
        k, v = self.kv(context).view(B, context.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.out(y.transpose(1, 2).reshape(B, S, D))


class Block(nn.Module):
    """Pre-norm transformer block."""

    def __init__(self, dim, heads):
        super().__init__()
        self.n1, self.attn = nn.LayerNorm(dim), Attention(dim, heads)
        self.n2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))

    def forward(self, x):
        x = x + self.attn(self.n1(x))
        return x + self.mlp(self.n2(x))


class PatchEncoder(nn.Module):
    """A ViT in DINOv2's shape: patch embedding, positions, transformer blocks."""

    def __init__(self, cfg):
        super().__init__()
        n = (cfg.image_size // cfg.patch) ** 2
        self.embed = nn.Conv2d(3, cfg.dim, cfg.patch, cfg.patch)
        self.pos = nn.Parameter(torch.randn(1, n, cfg.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads) for _ in range(cfg.encoder_layers))
        self.norm = nn.LayerNorm(cfg.dim)

    def forward(self, x):  # (B, 3, H, W) in [0, 1] -> (B, N, D)
        x = self.embed(x * 2 - 1).flatten(2).transpose(1, 2) + self.pos
        for b in self.blocks:
            x = b(x)
        return self.norm(x)


class DINOv2Encoder(nn.Module):
    """Frozen DINOv2 from a local torch.hub directory (no download), projected to D."""

    def __init__(self, cfg):
        super().__init__()
        if not cfg.dinov2_dir or not os.path.isdir(cfg.dinov2_dir):
            raise FileNotFoundError(f"--encoder dinov2 needs --dinov2-dir pointing at a local torch.hub "
                                    f"directory with DINOv2 (hubconf.py); got {cfg.dinov2_dir!r}")
        self.backbone = torch.hub.load(cfg.dinov2_dir, "dinov2_vits14", source="local")
        self.backbone.requires_grad_(False).eval()
        self.grid = cfg.image_size // cfg.patch
        self.proj = nn.Linear(self.backbone.embed_dim, cfg.dim)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))

    def train(self, mode=True):  # the backbone stays in eval mode
        super().train(mode)
        self.backbone.eval()
        return self

    def forward(self, x):  # (B, 3, H, W) -> (B, N, D), same grid as the ViT path
        x = F.interpolate(x, size=(14 * self.grid,) * 2, mode="bilinear", align_corners=False)
        with torch.no_grad():
            tokens = self.backbone.forward_features((x - self.mean) / self.std)["x_norm_patchtokens"]
        return self.proj(tokens)


class SpatioTemporalBlock(nn.Module):
    """Factorised attention: within each frame, then across frames per patch (non-causal)."""

    def __init__(self, dim, heads):
        super().__init__()
        self.spatial, self.temporal = Block(dim, heads), Block(dim, heads)

    def forward(self, x):  # (B, T, N, D)
        B, T, N, D = x.shape
        x = self.spatial(x.reshape(B * T, N, D)).view(B, T, N, D)
        x = self.temporal(x.transpose(1, 2).reshape(B * N, T, D)).view(B, N, T, D).transpose(1, 2)
        return x


# ---- Noise-substitution vector quantisation (Eq. 1, NSVQ) with code refresh -----------------------
class NSVQ(nn.Module):
    """Nearest-entry quantisation against a learnable codebook.

    Training: l = h + ||h - e*|| / ||n|| * n with n ~ N(0, I), so gradients reach
    both the encoder (through h) and the codebook (through ||h - e*||) with no
    codebook loss. Eval: the hard code l = e*.

    With `l2` both h and the codes live on the unit sphere (cosine distance):
    robot transitions are small next to egocentric ones (a static vs a moving
    camera), and without it they all fall on the code nearest the origin.
    """

    def __init__(self, num_codes, dim, threshold=0.015, l2=True):
        super().__init__()
        self.codebook = nn.Parameter(torch.randn(num_codes, dim) * 0.5)
        self.threshold, self.l2 = threshold, l2
        self.register_buffer("usage", torch.zeros(num_codes))
        self._recent = None  # a batch of recent inputs: refreshed codes are drawn from it

    def codes(self):  # (K, d_q)
        return F.normalize(self.codebook, dim=-1) if self.l2 else self.codebook

    def project(self, h):
        return F.normalize(h, dim=-1) if self.l2 else h

    def nearest(self, h):  # h (..., d_q) -> indices (...)
        h, c = self.project(h), self.codes()
        d = h.pow(2).sum(-1, keepdim=True) - 2 * h @ c.t() + c.pow(2).sum(-1)  # Eq. (1): ||h - e_j||^2
        return d.argmin(-1)

    def lookup(self, idx):  # indices (...) -> codebook embeddings (..., d_q)
        return self.codes()[idx]

    def forward(self, h):
        h = self.project(h)
        idx = self.nearest(h)
        q = self.lookup(idx)                                               # (..., d_q)
        if not self.training:
            return q, idx
        with torch.no_grad():
            self.usage += torch.bincount(idx.flatten(), minlength=len(self.usage)).float()
            self._recent = h.detach().reshape(-1, h.shape[-1])
        n = torch.randn_like(h)
        err = (h - q).norm(dim=-1, keepdim=True)
        return h + err / (n.norm(dim=-1, keepdim=True) + 1e-8) * n, idx

    @torch.no_grad()
    def refresh(self):
        """Replace codes whose usage share fell below the threshold with recent
        encoder outputs plus small noise. Returns how many were replaced."""
        total = self.usage.sum()
        if total == 0 or self._recent is None:
            return 0
        dead = (self.usage / total) < self.threshold
        n_dead = int(dead.sum())
        if n_dead:
            pick = torch.randint(len(self._recent), (n_dead,), device=self._recent.device)
            self.codebook.data[dead] = self._recent[pick] + 0.01 * torch.randn_like(self._recent[pick])
        self.usage.zero_()
        return n_dead


def perplexity(indices, num_codes):
    p = torch.bincount(indices.flatten(), minlength=num_codes).float()
    p = p / p.sum().clamp(min=1)
    return float(torch.exp(-(p * (p + 1e-10).log()).sum()))


# ---- Decoders -------------------------------------------------------------------------------------
class ForwardDecoder(nn.Module):
    """Causal forward decoder: [patch tokens of o_{k-1}; projected l_k] -> o_k.
    Predicts the change o_k - o_{k-1}, so copying needs no capacity."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.latent_proj = nn.Linear(cfg.code_dim, cfg.dim)
        self.latent_pos = nn.Parameter(torch.randn(1, cfg.latent_tokens, cfg.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads) for _ in range(cfg.decoder_layers))
        self.norm = nn.LayerNorm(cfg.dim)
        self.head = nn.Linear(cfg.dim, cfg.patch * cfg.patch * 3)
        nn.init.zeros_(self.head.weight)  # start as "copy o_{k-1}": the latent must earn every change
        nn.init.zeros_(self.head.bias)

    def forward(self, prev_frame, prev_tokens, latent):
        # prev_frame (B, 3, H, W), prev_tokens (B, N, D), latent (B, L, d_q)
        N = prev_tokens.shape[1]
        x = torch.cat([prev_tokens, self.latent_proj(latent) + self.latent_pos], 1)   # (B, N+L, D)
        for b in self.blocks:
            x = b(x)
        tokens = self.norm(x[:, :N])                                                   # (B, N, D)
        delta = unpatchify(self.head(tokens), self.cfg.patch, 3)
        pred = prev_frame + delta
        # Clamping in training would zero the gradient of saturated pixels for good.
        return (pred if self.training else pred.clamp(0, 1)), tokens


class TwoWayBlock(nn.Module):
    """SAM's two-way transformer block: prompt self-attention, prompt->image,
    MLP, image->prompt cross attention."""

    def __init__(self, dim, heads):
        super().__init__()
        self.self_attn, self.t2i, self.i2t = Attention(dim, heads), Attention(dim, heads), Attention(dim, heads)
        self.n1, self.n2, self.n3, self.n4 = (nn.LayerNorm(dim) for _ in range(4))
        self.mlp = nn.Sequential(nn.Linear(dim, 2 * dim), nn.GELU(), nn.Linear(2 * dim, dim))

    def forward(self, tokens, image):
        tokens = self.n1(tokens + self.self_attn(tokens))
        tokens = self.n2(tokens + self.t2i(tokens, image))
        tokens = self.n3(tokens + self.mlp(tokens))
        image = self.n4(image + self.i2t(image, tokens))
        return tokens, image


class MaskDecoder(nn.Module):
    """SAM-style decoder. Image tokens: the detached reconstruction tokens;
    prompt: the projected latent action. Outputs per-pixel logits (1 channel for
    the mask, 2 for optical flow) and, for masks, a predicted IoU. As in SAM 2,
    the upsampled image embedding gets a full-resolution skip: here a small conv
    over the (detached) reconstruction of o_k, since one 8x8 patch token is about
    as large as a whole egocentric hand."""

    def __init__(self, cfg, out_channels=1):
        super().__init__()
        self.cfg, self.out_channels, m = cfg, out_channels, cfg.mask_dim
        self.image_in = nn.Linear(cfg.dim, m)
        self.image_pos = nn.Parameter(torch.randn(1, (cfg.image_size // cfg.patch) ** 2, m) * 0.02)
        self.prompt_in = nn.Linear(cfg.code_dim, m)
        self.output_tokens = nn.Parameter(torch.randn(1, 1 + out_channels, m) * 0.02)  # iou + one per channel
        self.blocks = nn.ModuleList(TwoWayBlock(m, cfg.heads) for _ in range(2))
        self.final = Attention(m, cfg.heads)
        self.upscale = nn.Linear(m, cfg.patch * cfg.patch * 16)       # per patch: 16 features per pixel
        self.skip = nn.Sequential(nn.Conv2d(3, 16, 3, padding=1), nn.GELU(), nn.Conv2d(16, 16, 3, padding=1))
        self.hyper = nn.Sequential(nn.Linear(m, m), nn.GELU(), nn.Linear(m, 16))
        self.iou_head = nn.Sequential(nn.Linear(m, m), nn.GELU(), nn.Linear(m, 1))

    def forward(self, recon_tokens, latent, recon_frame):
        # recon_tokens (B, N, D) and recon_frame (B, 3, H, W), detached by the caller; latent (B, L, d_q)
        B = latent.shape[0]
        image = self.image_in(recon_tokens) + self.image_pos
        tokens = torch.cat([self.output_tokens.expand(B, -1, -1), self.prompt_in(latent)], 1)
        for blk in self.blocks:
            tokens, image = blk(tokens, image)
        tokens = tokens + self.final(tokens, image)
        pixels = unpatchify(self.upscale(image), self.cfg.patch, 16)                   # (B, 16, H, W)
        pixels = pixels + self.skip(recon_frame * 2 - 1)                               # full-resolution skip
        weights = self.hyper(tokens[:, 1:1 + self.out_channels])                      # (B, C, 16)
        logits = torch.einsum("bcf,bfhw->bchw", weights, pixels)
        iou = torch.sigmoid(self.iou_head(tokens[:, 0])).squeeze(-1)
        return logits, iou


def unpatchify(x, p, C):  # (B, N, p*p*C) -> (B, C, H, W)
    B, N, _ = x.shape
    g = int(math.isqrt(N))
    x = x.view(B, g, g, p, p, C).permute(0, 5, 1, 3, 2, 4)
    return x.reshape(B, C, g * p, g * p)


# ---- Losses: Eq. (2) ------------------------------------------------------------------------------
def _gaussian_window(size=5, sigma=1.2, channels=3, device=None):
    g = torch.exp(-(torch.arange(size, device=device) - size // 2) ** 2 / (2 * sigma ** 2))
    g = (g / g.sum())[:, None] @ (g / g.sum())[None, :]
    return g.expand(channels, 1, size, size).contiguous()


def ssim_loss(x, y, scales=2):
    """1 - SSIM at several scales: a perceptual term that needs no downloaded
    weights (LPIPS's ImageNet weights are not available offline)."""
    loss, w = 0.0, _gaussian_window(device=x.device)
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    for s in range(scales):
        if s:
            x, y = F.avg_pool2d(x, 2), F.avg_pool2d(y, 2)
        mu_x, mu_y = F.conv2d(x, w, padding=2, groups=3), F.conv2d(y, w, padding=2, groups=3)
        sxx = F.conv2d(x * x, w, padding=2, groups=3) - mu_x ** 2
        syy = F.conv2d(y * y, w, padding=2, groups=3) - mu_y ** 2
        sxy = F.conv2d(x * y, w, padding=2, groups=3) - mu_x * mu_y
        ssim = ((2 * mu_x * mu_y + C1) * (2 * sxy + C2)) / ((mu_x ** 2 + mu_y ** 2 + C1) * (sxx + syy + C2))
        loss = loss + (1 - ssim.mean(dim=(1, 2, 3)))
    return loss / scales  # (B,)


class LPIPSLoss(nn.Module):
    """Real LPIPS where the `lpips` package and its weights are installed."""

    def __init__(self):
        super().__init__()
        try:
            import lpips
        except ImportError as e:
            raise ImportError("--perceptual lpips needs the `lpips` package and its weights; "
                              "use --perceptual ssim offline") from e
        self.net = lpips.LPIPS(net="alex").requires_grad_(False).eval()

    def forward(self, x, y):
        return self.net(x * 2 - 1, y * 2 - 1).flatten()


def mask_loss(logits, pred_iou, target):
    """L_mask = BCE + Dice + IoU-prediction MSE (SAM). Per sample: (B,).
    logits (B, H, W), pred_iou (B,), target (B, H, W) in {0, 1}."""
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none").mean((1, 2))
    p = torch.sigmoid(logits)
    inter = (p * target).sum((1, 2))
    dice = 1 - (2 * inter + 1) / (p.sum((1, 2)) + target.sum((1, 2)) + 1)
    with torch.no_grad():
        hard = (logits > 0).float()
        i = (hard * target).sum((1, 2))
        u = ((hard + target) > 0).float().sum((1, 2))
        iou = torch.where(u > 0, i / u.clamp(min=1), torch.ones_like(u))
    return bce + dice + (pred_iou - iou) ** 2


def dense_flow(a, b):
    """Farneback optical flow between two uint8 RGB frames (H, W, 3) -> (H, W, 2) pixels;
    one parameter set (2 levels, 9 px window) for 64x64 frames, used everywhere."""
    import cv2
    gray = lambda x: cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    return cv2.calcOpticalFlowFarneback(gray(a), gray(b), None, 0.5, 2, 9, 3, 5, 1.1, 0)


def farneback_flow(prev, nxt):
    """Optical-flow targets for the Flow ablation: (B, 2, H, W) in pixels / 4."""
    u8 = lambda x: (x.permute(1, 2, 0).cpu().numpy() * 255).astype(np.uint8)
    out = [dense_flow(u8(a), u8(b)) for a, b in zip(prev, nxt)]
    return torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).to(prev.device) / 4.0


# ---- The tokenizer --------------------------------------------------------------------------------
class LatentActionTokenizer(nn.Module):
    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        g = cfg.image_size // cfg.patch
        if g % 4:
            raise ValueError(f"image_size/patch must be a multiple of 4 (got {g}) to compress to L tokens")
        self.encoder = DINOv2Encoder(cfg) if cfg.encoder == "dinov2" else PatchEncoder(cfg)
        self.time_pos = nn.Parameter(torch.randn(1, cfg.clip_frames, 1, cfg.dim) * 0.02)
        self.st_blocks = nn.ModuleList(SpatioTemporalBlock(cfg.dim, cfg.heads) for _ in range(cfg.st_layers))
        # Spatial compression of F_k - F_{k-1}: grid g x g -> L tokens.
        s = int(math.isqrt(cfg.latent_tokens))
        if s * s != cfg.latent_tokens:
            raise ValueError(f"latent_tokens must be a square number, got {cfg.latent_tokens}")
        k = g // s
        self.compress = nn.Sequential(nn.Conv2d(cfg.dim, cfg.dim, k // 2 if k > 1 else 1, k // 2 if k > 1 else 1),
                                      nn.GELU(), nn.Conv2d(cfg.dim, cfg.code_dim, 2 if k > 1 else 1,
                                                           2 if k > 1 else 1))
        self.nsvq = NSVQ(cfg.codebook_size, cfg.code_dim, cfg.refresh_threshold, cfg.l2_codes)
        self.decoder = ForwardDecoder(cfg)
        self.aux = (MaskDecoder(cfg, 1) if cfg.aux == "mask" else MaskDecoder(cfg, 2) if cfg.aux == "flow"
                    else None)
        self.perc = LPIPSLoss() if cfg.perceptual == "lpips" else None

    @classmethod
    def from_checkpoint(cls, path):
        """The tokenizer of a finished run (train.py's runs/<name>/ckpt.pt), in eval mode."""
        again = "train it with python train.py --stage tokenizer"
        if not os.path.exists(path):
            raise FileNotFoundError(f"no tokenizer at {path}: {again}")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            model = cls(TokenizerConfig(**state["config"]))
            model.load_state_dict(state["model"])
        except Exception as e:  # unreadable, or made by another version of this code
            reason = " ".join(str(e).split())[:200] or type(e).__name__
            raise ValueError(f"tokenizer checkpoint {path} is corrupt or does not match this code's tokenizer "
                             f"({reason}): {again}") from None
        if not state.get("done", False):
            raise ValueError(f"tokenizer checkpoint {path} is from an unfinished run: {again} to finish it")
        return model.eval()

    def patch_tokens(self, frames):  # (B, T, 3, H, W) -> (B, T, N, D), per frame, no temporal mixing
        B, T = frames.shape[:2]
        return self.encoder(frames.flatten(0, 1)).view(B, T, -1, self.cfg.dim)

    def transitions(self, frames, patch_tokens=None):
        """h_k for k = 1..T-1 from the spatio-temporal features: (B, T-1, L, d_q)."""
        if frames.ndim != 5 or frames.shape[2] != 3 or frames.shape[-1] != self.cfg.image_size:
            raise ValueError(f"frames must be (B, T, 3, {self.cfg.image_size}, {self.cfg.image_size}) "
                             f"in [0, 1], got {tuple(frames.shape)}")
        P = self.patch_tokens(frames) if patch_tokens is None else patch_tokens
        B, T, N, D = P.shape
        x = P + self.time_pos[:, :T]
        for blk in self.st_blocks:
            x = blk(x)                                                    # F_k  (B, T, N, D)
        diff = (x[:, 1:] - x[:, :-1]).flatten(0, 1)                       # F_k - F_{k-1}
        g = int(math.isqrt(N))
        h = self.compress(diff.transpose(1, 2).reshape(-1, D, g, g))     # (B(T-1), d_q, s, s)
        return h.flatten(2).transpose(1, 2).reshape(B, T - 1, self.cfg.latent_tokens, self.cfg.code_dim)

    @torch.no_grad()
    def encode(self, frames, kind="code"):
        """frames (B, T, 3, H, W) in [0, 1] -> (code indices (B, T-1, L), latent actions
        l (B, T-1, L, d_q)): the codebook embeddings (kind "code", the paper's targets) or
        the projected h_k before quantisation (kind "h", their continuous relaxation)."""
        h = self.transitions(frames)
        idx = self.nsvq.nearest(h)
        return idx, self.nsvq.project(h) if kind == "h" else self.nsvq.lookup(idx)

    @torch.no_grad()
    def decode(self, prev_frame, latent):
        """(o_{k-1} (B, 3, H, W), l_k (B, L, d_q)) -> (o_k, mask probability or None)."""
        pred, tokens = self.decoder(prev_frame, self.encoder(prev_frame), latent)
        mask = None
        if isinstance(self.aux, MaskDecoder) and self.aux.out_channels == 1:
            mask = torch.sigmoid(self.aux(tokens, latent, pred)[0][:, 0])
        return pred, mask

    def forward(self, frames, masks=None, valid=None):
        """Training losses for a clip batch. frames (B, T, 3, H, W), masks
        (B, T, H, W) or None, valid (B, T-1) marks real (unpadded) transitions."""
        cfg = self.cfg
        B, T = frames.shape[:2]
        P = self.patch_tokens(frames)
        h = self.transitions(frames, P)
        latent, idx = self.nsvq(h)                                        # (B, T-1, L, d_q)
        prev = frames[:, :-1].flatten(0, 1)
        target = frames[:, 1:].flatten(0, 1)
        pred, tokens = self.decoder(prev, P[:, :-1].flatten(0, 1), latent.flatten(0, 1))
        valid = torch.ones(B, T - 1, device=frames.device) if valid is None else valid.float()
        v = valid.flatten()
        l1 = (pred - target).abs().mean((1, 2, 3))
        mse = (pred - target).pow(2).mean((1, 2, 3))
        perc = self.perc(pred, target) if self.perc is not None else ssim_loss(pred, target)
        aux = torch.zeros_like(l1)
        # The aux head's prompt: the latent, with only `aux_grad` of the aux gradient
        # flowing back into it (at CPU scale the full gradient drowns reconstruction).
        prompt = latent.flatten(0, 1)
        prompt = prompt.detach() + cfg.aux_grad * (prompt - prompt.detach())
        if self.aux is not None and self.aux.out_channels == 1 and masks is not None:
            logits, iou = self.aux(tokens.detach(), prompt, pred.detach())
            aux = mask_loss(logits[:, 0], iou, masks[:, 1:].flatten(0, 1).float())
        elif self.aux is not None and self.aux.out_channels == 2:
            logits, _ = self.aux(tokens.detach(), prompt, pred.detach())
            aux = (logits - farneback_flow(prev, target)).abs().mean((1, 2, 3))
        per = l1 + cfg.lambda_mse * mse + cfg.lambda_perc * perc + cfg.lambda_mask * aux  # Eq. (2), per transition
        denom = v.sum().clamp(min=1)
        loss = (per * v).sum() / denom
        with torch.no_grad():
            terms = (("l1", l1), ("mse", mse), ("perc", perc), ("aux", aux))
            logs = {k: float((x * v).sum() / denom) for k, x in terms}
        return loss, dict(logs, indices=idx)
