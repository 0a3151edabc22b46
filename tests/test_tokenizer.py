"""tokenizer.py: NSVQ, code refresh, causality of the forward decoder, the mask
loss, speed alignment and rebalancing, and bad input."""
import textwrap

import numpy as np
import pytest
import torch

import data
import egocentric
import files
import tokenizer as tok
from experiments import tokenizer_probe


def tiny_cfg(**kw):
    return tok.TokenizerConfig(**{**dict(dim=32, heads=2, decoder_layers=1, mask_dim=32), **kw})


@pytest.mark.parametrize("l2", [True, False])
def test_nsvq_gradients_and_hard_codes(l2):
    torch.manual_seed(0)
    q = tok.NSVQ(8, 4, l2=l2)
    h = torch.randn(16, 4, requires_grad=True)
    out, idx = q(h)
    out.pow(2).sum().backward()
    assert h.grad is not None and h.grad.abs().sum() > 0
    assert q.codebook.grad is not None and q.codebook.grad[idx.unique()].abs().sum() > 0
    assert not torch.allclose(out, q.lookup(idx))  # noise substitution, not the code itself
    q.eval()
    hard, idx2 = q(h)
    assert torch.equal(hard, q.lookup(idx2))
    norm = (lambda x: x / x.norm(dim=-1, keepdim=True)) if l2 else (lambda x: x)
    d = torch.cdist(norm(h), norm(q.codebook))
    assert torch.equal(idx2, d.argmin(-1))  # Eq. (1): nearest entry (on the unit sphere with l2)
    if l2:  # the scale of h does not decide its code
        assert torch.equal(q(h * 0.01)[1], idx2) and torch.allclose(hard.norm(dim=-1), torch.ones(16))


@pytest.mark.parametrize("l2", [True, False])
def test_nsvq_noise_has_the_quantisation_errors_magnitude(l2):
    """NSVQ's substitute l = h' + ||h' - e*|| n / ||n||: l sits exactly as far from the
    (projected) input h' as its nearest code does, in a random direction."""
    torch.manual_seed(0)
    q = tok.NSVQ(8, 4, l2=l2).train()
    h = torch.randn(256, 4)
    out, idx = q(h)
    hp = q.project(h)
    assert torch.allclose((out - hp).norm(dim=-1), (hp - q.lookup(idx)).norm(dim=-1), atol=1e-5)
    direction = torch.nn.functional.normalize(out - hp, dim=-1)
    assert direction.mean(0).norm() < 0.25  # not the code's direction: unbiased noise


def test_refresh_replaces_dead_codes():
    torch.manual_seed(0)
    q = tok.NSVQ(8, 4, threshold=0.015, l2=False)
    q.codebook.data[1:] += 100.0  # only code 0 is ever nearest
    before = q.codebook.detach().clone()
    for _ in range(3):
        q(torch.randn(64, 4))
    assert q.usage[1:].sum() == 0
    assert q.refresh() == 7
    assert torch.equal(q.codebook[0], before[0]) and not torch.allclose(q.codebook[1:], before[1:])
    assert q.usage.sum() == 0  # counts restart so refresh keeps working through training
    q(torch.randn(256, 4))
    assert (q.usage > 0).sum() > 1


def test_forward_decoder_never_sees_the_target_frame():
    """Through LatentActionTokenizer.forward: with the latent held fixed, the prediction
    of o_k must not change when o_k (or anything later) does. A wrong frame index in
    forward (the decoder fed o_k, or o_k's patch tokens) fails this."""
    torch.manual_seed(0)
    m = tok.LatentActionTokenizer(tiny_cfg()).eval()
    torch.nn.init.normal_(m.decoder.head.weight, std=0.05)  # zero at init: the prediction would be o_{k-1} alone
    a = torch.rand(2, 5, 3, 64, 64)
    b = a.clone()
    b[:, 2:] = torch.rand(2, 3, 3, 64, 64)  # o_2 and everything later differ
    fixed = torch.randn(2, 4, 4, 32)        # (B, T-1, L, d_q)
    m.nsvq.forward = lambda h: (fixed, None)  # only the frames can carry o_2 to the decoder now
    preds = []
    m.decoder.register_forward_hook(lambda mod, inp, out: preds.append(out[0].view(2, 4, 3, 64, 64)))
    with torch.no_grad():
        m(a), m(b)
    assert torch.equal(preds[0][:, :2], preds[1][:, :2])           # o_1 and o_2 predicted alike
    assert not torch.allclose(preds[0][:, 2:], preds[1][:, 2:])     # o_3 is predicted from the changed o_2
    # ... while the latent itself does carry the transition: it changes with o_2.
    assert not torch.allclose(m.transitions(a)[:, 1], m.transitions(b)[:, 1])


def test_mask_loss_zero_for_perfect_prediction():
    target = (torch.rand(3, 64, 64) > 0.7).float()
    target[2] = 0  # a frame without the manipulator
    logits = (target * 2 - 1) * 100
    loss = tok.mask_loss(logits, torch.ones(3), target)
    assert loss.max() < 1e-6
    assert tok.mask_loss(-logits, torch.ones(3), target)[:2].min() > 1.0


def test_training_losses_and_api():
    torch.manual_seed(0)
    for aux in ("mask", "flow", "none"):
        m = tok.LatentActionTokenizer(tiny_cfg(aux=aux))
        frames, masks = torch.rand(2, 5, 3, 64, 64), torch.rand(2, 5, 64, 64) > 0.5
        loss, logs = m(frames, masks, torch.tensor([[1, 1, 0, 0], [1, 1, 1, 1]]))
        loss.backward()
        assert torch.isfinite(loss) and (logs["aux"] > 0) == (aux != "none")
    m.eval()
    idx, lat = m.encode(frames)
    assert idx.shape == (2, 4, 4) and lat.shape == (2, 4, 4, 32) and torch.equal(lat, m.nsvq.lookup(idx))
    # The continuous kind: the projected h whose nearest code is that index, not the code itself.
    same, h = m.encode(frames, "h")
    assert torch.equal(same, idx) and torch.equal(m.nsvq.nearest(h), idx) and not torch.allclose(h, lat)
    assert torch.allclose(h.norm(dim=-1), torch.ones(2, 4, 4), atol=1e-5)  # l2_codes: on the unit sphere
    nxt, mask = m.decode(frames[:, 0], lat[:, 0])
    assert nxt.shape == (2, 3, 64, 64) and mask is None


def _moving_square(speed, frames=40, n=6):
    """A textured square moving `speed` px per frame over a textured background."""
    rng = np.random.default_rng(0)
    background = rng.integers(0, 80, (64, 64, 3), dtype=np.uint8)
    square = rng.integers(150, 255, (16, 16, 3), dtype=np.uint8)
    eps, masks = [], []
    for e in range(n):
        f = np.repeat(background[None], frames, 0)
        m = np.zeros((frames, 64, 64), bool)
        for t in range(frames):
            x = 4 + (3 * e + t * speed) % 40
            f[t, 20:36, x:x + 16] = square
            m[t, 20:36, x:x + 16] = True
        eps.append(f), masks.append(m)
    return eps, masks


def test_speed_alignment_and_rebalancing():
    robot = data.Source("robot", *_moving_square(4), is_robot=True)
    ego = data.Source("ego", *_moving_square(1, n=30))
    data.align_and_weight([robot, ego], robot_stride=2, robot_share=0.2)
    # 4 px against 1 px per frame: ego clips need 4x the robot's stride of 2.
    assert robot.stride == 2 and 7 <= ego.stride <= 9, (robot.motion, ego.motion, ego.stride)
    sampler = data.ClipSampler([robot, ego], clip_frames=5, seed=0)
    src = np.concatenate([sampler.sample(200)["source"].numpy() for _ in range(10)])
    assert abs((src == 0).mean() - 0.2) < 0.03  # robot ~20% of samples, not its 6/36 share of the data


def test_flipped_clips_mirror_frames_and_masks_together():
    eps, masks = _moving_square(0, n=1)  # a still square at x = 4..19
    s = data.Source("robot", eps, masks, stride=1, weight=1.0, is_robot=True)
    frame = torch.from_numpy(eps[0][0]).permute(2, 0, 1).float() / 255.0   # (3, H, W)
    mask = torch.from_numpy(masks[0][0])
    b = data.ClipSampler([s], 5, seed=0, flip=True).sample(64)
    mirrored = []
    for f, m in zip(b["frames"], b["masks"]):
        if torch.equal(f[0], frame):
            assert torch.equal(m[0], mask)
            mirrored.append(False)
        else:  # otherwise it must be the mirror image, and its mask the mirrored mask
            assert torch.equal(f[0], frame.flip(-1)) and torch.equal(m[0], mask.flip(-1))
            mirrored.append(True)
    assert 0.3 < np.mean(mirrored) < 0.7  # about half the clips
    b = data.ClipSampler([s], 5, seed=0).sample(16)  # no flip: never mirrored
    assert all(torch.equal(f[0], frame) for f in b["frames"])


def test_short_clips_are_padded_and_masked():
    s = data.Source("robot", [np.zeros((3, 64, 64, 3), np.uint8)], [np.zeros((3, 64, 64), bool)], stride=2,
                   weight=1.0, is_robot=True)
    frames, masks, valid = data.ClipSampler([s], 5).clip(0, 0, 0)  # frames 0, 2, then padding
    assert frames.shape == (5, 64, 64, 3) and valid.tolist() == [True, False, False, False]


def test_bad_input(tmp_path):
    m = tok.LatentActionTokenizer(tiny_cfg())
    with pytest.raises(ValueError, match="frames must be"):
        m.transitions(torch.rand(2, 5, 64, 64))
    with pytest.raises(FileNotFoundError, match="no episode"):
        data.load_sources(str(tmp_path), str(tmp_path))
    with pytest.raises(ValueError, match="no video sources"):
        data.align_and_weight([])
    (tmp_path / "bad.mp4").write_bytes(b"\x00" * 100)
    with pytest.raises(ValueError, match="bad.mp4"):
        egocentric.load_video_folder(str(tmp_path))


def test_dinov2_loading_path_with_a_stand_in(tmp_path):
    """--encoder dinov2 loads from a local torch.hub directory; here a stand-in model."""
    (tmp_path / "hubconf.py").write_text(textwrap.dedent('''
        import torch
        class Stub(torch.nn.Module):
            embed_dim = 24
            def __init__(self):
                super().__init__()
                self.p = torch.nn.Conv2d(3, 24, 14, 14)
            def forward_features(self, x):
                return {"x_norm_patchtokens": self.p(x).flatten(2).transpose(1, 2)}
        def dinov2_vits14(**kw):
            return Stub()
    '''))
    m = tok.LatentActionTokenizer(tiny_cfg(encoder="dinov2", dinov2_dir=str(tmp_path)))
    loss, _ = m(torch.rand(1, 5, 3, 64, 64), torch.zeros(1, 5, 64, 64, dtype=torch.bool))
    loss.backward()
    assert all(p.grad is None for p in m.encoder.backbone.parameters())  # frozen
    assert m.encoder.proj.weight.grad is not None
    with pytest.raises(FileNotFoundError, match="dinov2"):
        tok.LatentActionTokenizer(tiny_cfg(encoder="dinov2", dinov2_dir=str(tmp_path / "missing")))


@pytest.mark.parametrize("aux", ["mask", "flow"])
def test_aux_gradient_reaches_the_latent_only_when_asked(aux):
    """aux_grad = 0: the aux head reads the latent but does not shape it; 1: the paper's
    setting. At initialisation the decoder's head is zero, so reconstruction sends no
    gradient to the latent yet: whatever reaches the encoder's compression came through
    the aux head."""
    frames, masks = torch.rand(2, 3, 3, 64, 64), torch.rand(2, 3, 64, 64) > 0.5
    grads = {}
    for g in (0.0, 1.0):
        torch.manual_seed(0)
        m = tok.LatentActionTokenizer(tiny_cfg(aux=aux, aux_grad=g, clip_frames=3))
        loss, _ = m(frames, masks)
        loss.backward()
        grads[g] = m.compress[0].weight.grad
    assert grads[0.0] is None or grads[0.0].abs().max() == 0
    assert grads[1.0] is not None and grads[1.0].abs().max() > 0


def test_mask_copy_baseline_scores_what_it_says():
    """mask_iou_copy is the IoU of the previous frame's true mask with the current one:
    1 for a still manipulator, 0 for one that jumps to disjoint pixels, 0.5 for one that
    grows to twice its area. Padded transitions are not scored."""
    class Clips:
        def __init__(self, masks, valid):
            self.masks, self.valid = masks, valid

        def sample(self, batch):
            return {"frames": torch.rand(len(self.masks), 3, 3, 64, 64), "masks": self.masks,
                    "valid": self.valid}

    still = torch.zeros(2, 3, 64, 64, dtype=torch.bool)
    still[:, :, 10:20, 10:20] = True
    jump = torch.zeros_like(still)
    jump[:, 0, :8, :8], jump[:, 1, -8:, -8:], jump[:, 2, :8, :8] = True, True, True
    grow = torch.zeros_like(still)
    grow[:, 0, :8, :8], grow[:, 1, :8, :16], grow[:, 2, :8, :16] = True, True, True
    model = tok.LatentActionTokenizer(tiny_cfg(clip_frames=3))
    every = torch.ones(2, 2, dtype=torch.bool)
    for masks, valid, expected in ((still, every, 1.0), (jump, every, 0.0),
                                   (grow, torch.tensor([[True, False]] * 2), 0.5)):
        res = tokenizer_probe.evaluate_tokenizer(model, Clips(masks, valid), batches=1)
        assert res["mask_iou_copy"] == pytest.approx(expected), expected


def test_a_checkpoint_from_another_tokenizer_fails_with_one_line(tmp_path):
    """A checkpoint that lacks some of this code's weights (e.g. one made before the mask
    head's full-resolution skip) names itself and what to do, in one line."""
    import dataclasses
    cfg = tiny_cfg()
    state = tok.LatentActionTokenizer(cfg).state_dict()
    state = {k: v for k, v in state.items() if not k.startswith("aux.skip.")}
    path = str(tmp_path / "ckpt.pt")
    files.save_checkpoint({"model": state, "config": dataclasses.asdict(cfg), "done": True}, path)
    with pytest.raises(ValueError, match="does not match this code's tokenizer") as e:
        tok.LatentActionTokenizer.from_checkpoint(path)
    assert "\n" not in str(e.value) and path in str(e.value)
