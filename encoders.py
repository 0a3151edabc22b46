"""The encoders the paper takes pre-trained, made small enough to train here (Method,
"Latent Action as Intention": o_t and the future frames enter the video expert as a
frozen VAE's latents; the instruction through the video model's text encoder):

  encode_frames   z: the frozen "VAE", pixel patches of the 2x average-pooled frame
  ObservationStem o_t: a residual conv stem at full resolution, with keypoint tokens
  build_vocabulary, tokenize_instruction: a bag of words for the text encoder

wam.py's WorldActionModel owns them; nothing here is trained apart from it.
"""
import torch
import torch.nn as nn
import torch.nn.functional as F


def tokenize_instruction(text):
    """The stand-in text encoder's tokeniser: lower-case words, punctuation dropped."""
    return text.lower().replace(",", " ").replace(".", " ").replace(":", " ").split()


def build_vocabulary(instructions):
    """Sorted words of the training instructions: WAMConfig.vocab."""
    return sorted({w for text in instructions for w in tokenize_instruction(text)})


def encode_frames(frames, cfg):
    """The frozen image encoder for z: pixel patches of a 2x average-pooled frame,
    in [-1, 1]. frames (B, T, 3, H, W) in [0, 1] -> (B, T, N, 8*8*3)."""
    B, T = frames.shape[:2]
    x = F.avg_pool2d(frames.flatten(0, 1) * 2 - 1, cfg.video_pool)
    p = cfg.video_patch
    C, H, W = x.shape[1:]
    x = x.view(B * T, C, H // p, p, W // p, p).permute(0, 2, 4, 3, 5, 1).reshape(B, T, -1, p * p * C)
    return x


class ObservationStem(nn.Module):
    """The clean current frame at full resolution, as a small residual conv net: one
    stage per width, each a stride-2 3x3 convolution and a residual stride-1 one
    (GroupNorm, GELU), 64x64 -> 8x8 maps. Two kinds of tokens come out of it:
      - grid^2 = 16 feature tokens (the last map pooled to the grid);
      - one keypoint token: a spatial softmax over the last map gives `keypoints`
        expected (x, y) image positions (Levine et al., 2016), with the map's mean.
    A 4x4 token grid says which 16x16-pixel cell a block is in; the keypoints say
    where in it, to a pixel. The frozen 2x-pooled patches of z leave a block 2-3
    pixels wide, too little for cm-level control. The instruction modulates every
    stage (FiLM, as in RT-1): which block is the named one is decided where colours
    are still pixels, not after pooling into tokens."""

    def __init__(self, dim, image_size, grid, widths=(16, 32, 64), keypoints=32):
        super().__init__()
        self.grid = grid
        chans = (3,) + tuple(widths)
        self.down = nn.ModuleList(nn.Conv2d(chans[i], chans[i + 1], 3, 2, 1) for i in range(len(widths)))
        self.res = nn.ModuleList(nn.Conv2d(c, c, 3, 1, 1) for c in widths)
        self.norm_down = nn.ModuleList(nn.GroupNorm(8, c) for c in widths)
        self.norm_res = nn.ModuleList(nn.GroupNorm(8, c) for c in widths)
        self.films = nn.ModuleList(nn.Linear(dim, 2 * c) for c in widths)
        for f in self.films:  # zero-init: starts as the plain stem
            nn.init.zeros_(f.weight)
            nn.init.zeros_(f.bias)
        self.to_tokens = nn.Linear(widths[-1], dim)
        self.keypoint_maps = nn.Conv2d(widths[-1], keypoints, 1)
        self.to_keypoint_token = nn.Linear(2 * keypoints + widths[-1], dim)
        side = image_size // 2 ** len(widths)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, side), torch.linspace(-1, 1, side), indexing="ij")
        self.register_buffer("coords", torch.stack([xs.flatten(), ys.flatten()], -1), persistent=False)  # (hw, 2)

    def forward(self, x, lang=None):
        """x (B, 3, H, W) in [0, 1], lang (B, D) -> grid tokens (B, grid^2, D), keypoint token (B, 1, D)."""
        x = x * 2 - 1
        for i in range(len(self.down)):
            x = F.gelu(self.norm_down[i](self.down[i](x)))
            h = self.norm_res[i](self.res[i](x))
            if lang is not None:
                gamma, beta = self.films[i](lang)[:, :, None, None].chunk(2, 1)  # (B, C, 1, 1) each
                h = h * (1 + gamma) + beta
            x = F.gelu(h) + x                                                     # (B, C, h, w)
        grid = F.adaptive_avg_pool2d(x, self.grid).flatten(2).transpose(1, 2)     # (B, grid^2, C)
        attn = self.keypoint_maps(x).flatten(2).softmax(-1)                       # (B, K, hw)
        keypoints = (attn @ self.coords).flatten(1)                               # (B, 2K): expected (x, y)
        kp = self.to_keypoint_token(torch.cat([keypoints, x.mean((2, 3))], 1))
        return self.to_tokens(grid), kp[:, None]
