"""wam.py: the structured mask, information flow, caching, flow matching."""

import shutil

import numpy as np
import pytest
import torch

import encoders
import evaluate
import wam
import xarm_env

VOCAB = encoders.build_vocabulary(xarm_env.training_instructions())


def model(mode, **kw):
    torch.manual_seed(0)
    cfg = wam.WAMConfig(mode=mode, vocab=VOCAB, **{**dict(dim=32, heads=2, layers=2), **kw})
    m = wam.WorldActionModel(cfg)
    with torch.no_grad():  # zero-initialised outputs would make every test trivially pass
        for p in m.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return m.eval()


def inputs(B=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = {"base": torch.rand(B, 3, 64, 64, generator=g), "wrist": torch.rand(B, 3, 64, 64, generator=g)}
    return images, wam.WorldActionModel.words(model("fast"), ["open the drawer"] * B), torch.randn(B, 17, generator=g)


def test_attention_mask_rules_in_every_mode():
    groups = ["obs"] * 2 + ["video"] * 2 + ["latent"] * 2 + ["action"] * 2
    G = {g: [i for i, x in enumerate(groups) if x == g] for g in wam.GROUPS}
    expected_action = {"lawa": {"obs", "latent", "action"}, "fast": {"obs", "action"},
                       "joint": {"obs", "video", "action"}}
    for mode in wam.MODES:
        M = wam.attention_mask(groups, mode)
        assert M.shape == (8, 8) and M.dtype == torch.bool
        rules = {"obs": {"obs"}, "video": {"obs", "video"}, "latent": {"obs", "latent"},
                 "action": expected_action[mode]}
        for r, cols in rules.items():
            for c in wam.GROUPS:
                assert bool(M[G[r]][:, G[c]].all()) == (c in cols) and bool(M[G[r]][:, G[c]].any()) == (c in cols), (mode, r, c)
    with pytest.raises(ValueError, match="unknown mode"):
        wam.attention_mask(groups, "slow")
    with pytest.raises(ValueError, match="unknown token group"):
        wam.attention_mask(["obs", "future"], "lawa")


def _velocities(m, y, images, words, state, tau=0.6):
    """Inference's velocities (denoise_step on encode_observation's cache) for the branches y."""
    cache = m.encode_observation(images, words, state)
    return m.denoise_step(y, cache, torch.full((images["base"].shape[0],), tau))[0]


def _branches(m, B=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = m.cfg
    y = {"video": torch.randn(B, c.video_frames, c.frame_tokens, c.patch_dim, generator=g),
         "action": torch.randn(B, c.horizon, c.action_dim, generator=g)}
    if c.mode == "lawa":
        y["latent"] = torch.randn(B, c.video_frames * c.latent_tokens, c.code_dim, generator=g)
    return y


@torch.no_grad()
def test_denoising_reads_no_future_video_and_lawa_reads_its_latents():
    images, words, state = inputs()
    for mode in ("lawa", "fast"):
        m = model(mode)
        y = _branches(m)
        v1 = _velocities(m, y, images, words, state)["action"]
        y2 = dict(y, video=torch.randn_like(y["video"]))
        v2 = _velocities(m, y2, images, words, state)["action"]
        assert torch.allclose(v1, v2, atol=1e-6, rtol=0), f"{mode}: action velocities depend on the future video"
    m = model("lawa")
    y = _branches(m)
    v1 = _velocities(m, y, images, words, state)
    v3 = _velocities(m, dict(y, latent=torch.randn_like(y["latent"])), images, words, state)
    assert (v1["action"] - v3["action"]).abs().max() > 1e-4, "lawa's actions ignore the latent intention"
    assert torch.allclose(v1["video"], v3["video"], atol=1e-6, rtol=0)  # video cannot see the latents either
    # Joint-WAM's actions do read the future video.
    m = model("joint")
    y = _branches(m)
    assert not torch.allclose(_velocities(m, y, images, words, state)["action"],
                              _velocities(m, dict(y, video=torch.randn_like(y["video"])), images, words, state)["action"])


def _batch(m, B=2, seed=0):
    """A training batch for m's mode, every target valid."""
    g, c = torch.Generator().manual_seed(seed), m.cfg
    images, words, state = inputs(B, seed)
    batch = {**images, "words": words, "state": state,
             "future": torch.rand(B, c.video_frames, 3, c.image_size, c.image_size, generator=g),
             "future_valid": torch.ones(B, c.video_frames, dtype=torch.bool),
             "action": torch.rand(B, c.horizon, c.action_dim, generator=g) * 2 - 1,
             "action_valid": torch.ones(B, c.horizon, dtype=torch.bool)}
    if c.mode == "lawa":
        batch["latent"] = torch.randn(B, c.video_frames, c.latent_tokens, c.code_dim, generator=g)
        batch["latent_valid"] = torch.ones(B, c.video_frames, dtype=torch.bool)
    return batch


def _losses(m, batch, seed=3):
    torch.manual_seed(seed)  # the same noise and flow times for every call
    with torch.no_grad():
        return m(batch)[1]


def test_training_loss_reads_the_future_video_only_where_the_mask_allows():
    """forward() itself, twice under one seed with another future: the action loss is
    bit-equal for Fast-WAM and LAWA (the mask hides the future from the actions), and
    moves for Joint-WAM; LAWA's action loss moves with the latent targets."""
    for mode in wam.MODES:
        m = model(mode)
        batch = _batch(m)
        a = _losses(m, batch)
        b = _losses(m, dict(batch, future=torch.rand_like(batch["future"])))
        assert a["loss_video"] != b["loss_video"], mode  # the future did change the batch
        if mode == "joint":
            assert a["loss_action"] != b["loss_action"]
        else:
            assert a["loss_action"] == b["loss_action"], f"{mode}: the action loss reads the future video"
    m = model("lawa")
    batch = _batch(m)
    a, c = _losses(m, batch), _losses(m, dict(batch, latent=torch.randn_like(batch["latent"])))
    assert a["loss_action"] != c["loss_action"] and a["loss_video"] == c["loss_video"]


@torch.no_grad()
def test_the_video_branch_on_part_of_the_batch_leaves_the_other_losses_as_they_are(monkeypatch):
    """video_share: the video loss over the first rows only, the latent and action losses
    over every row, bit-equal to a full-video batch's where the mask hides the video from
    them (Fast-WAM, LAWA); Joint-WAM's actions read the video, so it keeps every row.
    Noise and flow times are made functions of the row alone, so that both calls see the
    same ones whatever the number of video rows."""
    models = {mode: (model(mode, video_share=1.0), model(mode, video_share=0.5)) for mode in wam.MODES}
    batches = {mode: _batch(models[mode][0], B=8) for mode in wam.MODES}
    # torch's own functions, patched for this test only (wam calls them as torch.*)
    monkeypatch.setattr(torch, "randn_like", lambda y: torch.sin(torch.arange(y.numel()).view(y.shape) + 0.5))
    monkeypatch.setattr(torch, "rand", lambda n, device=None: torch.linspace(0.2, 0.9, 8)[:n])
    for mode in ("fast", "lawa"):
        (full, part), batch = models[mode], batches[mode]
        a, b = full(batch)[1], part(batch)[1]
        assert {k: v for k, v in a.items() if k != "loss_video"} == {k: v for k, v in b.items() if k != "loss_video"}
        first = {k: v[:4] for k, v in batch.items()}
        assert b["loss_video"] == pytest.approx(full(first)[1]["loss_video"], rel=1e-6), mode
        assert a["loss_video"] != b["loss_video"]
    full, part = models["joint"]
    assert full(batches["joint"])[1] == part(batches["joint"])[1]


def test_shifted_tau_known_values():
    u = torch.tensor([0.0, 1 / 11, 0.25, 0.5, 1.0])
    assert torch.equal(wam.shifted_tau(u, 1.0), u)  # s = 1: uniform flow time
    expected = torch.tensor([0.0, 0.5, 2.5 / 3.25, 5 / 5.5, 1.0])  # 10u / (1 + 9u)
    assert torch.allclose(wam.shifted_tau(u, 10.0), expected, atol=1e-7)
    assert torch.allclose(wam.shifted_tau(torch.tensor([0.5]), 3.0), torch.tensor([0.75]))


@torch.no_grad()
def test_cached_equals_uncached():
    images, words, state = inputs()
    for mode in wam.MODES:
        m = model(mode)
        a = m.sample(images, words, state, use_cache=True, generator=torch.Generator().manual_seed(1))
        b = m.sample(images, words, state, use_cache=False, generator=torch.Generator().manual_seed(1))
        assert set(a) == set(b) == set(wam.INFER_BRANCHES[mode]) | ({"latent"} & set(a))
        for k in a:
            assert (a[k] - b[k]).abs().max() < 1e-5, (mode, k)
        assert a["action"].abs().max() > 0


@pytest.mark.skipif(not (shutil.which("g++") or shutil.which("c++")), reason="torch.compile on CPU needs a C++ compiler")
def test_compiled_denoising_step_computes_the_same():
    """experiments/latency.py --compile times torch.compile'd denoising steps: the speed-up
    must not change the sampled chunk (to 1e-5, as cached against uncached)."""
    images, words, state = inputs(B=1)
    m = model("lawa", layers=1)
    eager = m.sample(images, words, state, generator=torch.Generator().manual_seed(1))
    m.denoise_step = torch.compile(m.denoise_step, dynamic=False)
    compiled = m.sample(images, words, state, generator=torch.Generator().manual_seed(1))
    for k in eager:
        assert (eager[k] - compiled[k]).abs().max() < 1e-5, k


def test_predict_action_chunk_api_and_hooks():
    m = model("lawa")
    obs = {"base": np.zeros((64, 64, 3), np.uint8), "wrist": np.zeros((64, 64, 3), np.uint8),
           "state": np.zeros(17, np.float32)}
    a, out = m.predict_action_chunk(obs, "open the drawer", return_all=True, generator=torch.Generator().manual_seed(0))
    assert a.shape == (1, 8, 5) and np.all(np.abs(a) <= 1) and out["latent"].shape == (1, 4, 4, 32)
    g = torch.Generator().manual_seed(0)
    noisy = m.predict_action_chunk(obs, "open the drawer", generator=torch.Generator().manual_seed(0),
                                   latent_view=evaluate.gaussian_view(1.0, g))
    shuffled = m.predict_action_chunk(obs, "open the drawer", generator=torch.Generator().manual_seed(0),
                                      latent_view=evaluate.shuffle_view(m.cfg, [torch.Generator().manual_seed(0)]))
    assert not np.allclose(a, noisy) and not np.allclose(a, shuffled)
    with pytest.raises(ValueError, match="obs\\['base'\\]"):
        m.predict_action_chunk(dict(obs, base=np.zeros((32, 32, 3), np.uint8)), "open the drawer")


def test_a_given_latent_is_shown_clean_and_steers_the_actions(monkeypatch):
    """Table 3's oracle, through sample's latent_view: evaluate.given_view(l) shows l,
    normalised, at tau_lat = 0 at every step; another l gives other actions."""
    m = model("lawa")
    images, words, state = inputs()
    shape = (2, m.cfg.video_frames, m.cfg.latent_tokens, m.cfg.code_dim)
    l1, l2 = torch.randn(shape, generator=torch.Generator().manual_seed(1)), torch.randn(shape)
    seen, step = [], m.denoise_step

    def spy(y, cache, tau, *a):
        seen.append((y["latent"].clone(), {b: t.clone() for b, t in tau.items()}))
        return step(y, cache, tau, *a)
    monkeypatch.setattr(m, "denoise_step", spy)
    out = m.sample(images, words, state, generator=torch.Generator().manual_seed(0),
                   latent_view=evaluate.given_view(m, l1))
    shown = ((l1 - m.latent_mean) / m.latent_std).flatten(1, 2)
    assert len(seen) == m.cfg.denoise_steps
    assert all(torch.equal(y, shown) and torch.equal(t["latent"], torch.zeros(2)) for y, t in seen)
    assert [float(t["action"][0]) for _, t in seen] == pytest.approx([1 - i / m.cfg.denoise_steps
                                                                      for i in range(m.cfg.denoise_steps)])
    sample = lambda l: m.sample(images, words, state, generator=torch.Generator().manual_seed(0),
                                latent_view=evaluate.given_view(m, l))["action"]
    other, again = sample(l2), sample(l1)
    assert torch.equal(again, out["action"]) and not torch.allclose(other, out["action"], atol=1e-4)
    with pytest.raises(ValueError, match="latent expert"):
        model("fast").sample(images, words, state, latent_view=evaluate.given_view(m, l1))


def test_a_given_latent_on_the_forward_path_follows_the_actions_flow_time(monkeypatch):
    """given_view(l, None) shows (1 - tau) l + tau eps at the action's tau at every step, with
    eps the chunk's own initial latent noise: pure noise at the first step, near l at the last."""
    m = model("lawa")
    images, words, state = inputs()
    shape = (2, m.cfg.video_frames, m.cfg.latent_tokens, m.cfg.code_dim)
    l = torch.randn(shape, generator=torch.Generator().manual_seed(1))
    seen, step = [], m.denoise_step

    def spy(y, cache, tau, *a):
        seen.append((y["latent"].clone(), {b: t.clone() for b, t in tau.items()}))
        return step(y, cache, tau, *a)
    monkeypatch.setattr(m, "denoise_step", spy)
    m.sample(images, words, state, generator=torch.Generator().manual_seed(0), latent_view=evaluate.given_view(m, l, None))
    imagined = []
    monkeypatch.setattr(m, "denoise_step", lambda y, *a: imagined.append(y["latent"].clone()) or step(y, *a))
    m.sample(images, words, state, generator=torch.Generator().manual_seed(0))
    eps = imagined[0]  # the same generator draws the same initial latent noise
    shown = ((l - m.latent_mean) / m.latent_std).flatten(1, 2)
    for i, (y, tau) in enumerate(seen):
        t = 1 - i / m.cfg.denoise_steps
        assert torch.equal(tau["latent"], tau["action"]) and float(tau["latent"][0]) == pytest.approx(t)
        assert torch.allclose(y, (1 - t) * shown + t * eps, atol=1e-6)


def test_the_latent_runs_ahead_of_the_action_on_the_lead_grid(monkeypatch):
    """latent_lead = 0.5: at every step tau_lat = max(0, 2 tau_act - 1), so the latent is
    clean from the half-way step on and its Euler steps still add up to the whole path
    from noise to clean; the action's grid is the plain one. lead = 0 keeps one grid."""
    assert wam.lead_tau(0.8, 0.0) == 0.8 and torch.equal(wam.lead_tau(torch.tensor([0.3]), 0.0), torch.tensor([0.3]))
    assert [wam.lead_tau(t, 0.5) for t in (1.0, 0.75, 0.5, 0.2)] == [1.0, 0.5, 0.0, 0.0]
    images, words, state = inputs()
    for lead in (0.0, 0.5):
        m = model("lawa", latent_lead=lead)
        seen, step = [], m.denoise_step

        def spy(y, cache, tau, *a):
            seen.append({b: float(t[0]) for b, t in tau.items()})
            return step(y, cache, tau, *a)
        monkeypatch.setattr(m, "denoise_step", spy)
        m.sample(images, words, state, generator=torch.Generator().manual_seed(0))
        n = m.cfg.denoise_steps
        assert [s["action"] for s in seen] == pytest.approx([1 - i / n for i in range(n)])
        want = [max(0.0, (1 - i / n - lead) / (1 - lead)) for i in range(n)]
        assert [s["latent"] for s in seen] == pytest.approx(want)
        if lead:  # the latent's steps: 1 -> 0 over the first half, then nothing left to denoise
            assert seen[n // 2]["latent"] == 0.0 and seen[n // 2 - 1]["latent"] > 0


def test_tied_rows_train_on_the_pairs_the_lead_grid_walks(monkeypatch):
    """lead_share: those rows' tau_lat is lead_tau(tau_act); the others draw their own."""
    taus = []
    for share in (1.0, 0.0):
        m = model("lawa", latent_lead=0.5, lead_share=share)
        run = m.run
        monkeypatch.setattr(m, "run", lambda segs, ctx, t, *a, **k: taus.append(dict(t)) or run(segs, ctx, t, *a, **k))
        _losses(m, _batch(m, B=8))
    tied = [t for t in taus[:2] if "latent" in t]
    free = [t for t in taus[2:] if "latent" in t]
    assert tied and free
    for t in tied:
        assert torch.allclose(t["latent"], wam.lead_tau(t["action"], 0.5))
    assert not any(torch.allclose(t["latent"], wam.lead_tau(t["action"], 0.5)) for t in free)


def test_flow_matching_recovers_a_bimodal_action_distribution():
    """Actions are +0.5 or -0.5 (all dims) with equal probability for the same
    observation: flow matching must produce both modes, not their mean."""
    torch.manual_seed(0)
    m = wam.WorldActionModel(wam.WAMConfig(mode="fast", vocab=VOCAB, dim=32, heads=2, layers=2, horizon=2,
                                           video_stride=2, denoise_steps=20))
    opt = torch.optim.AdamW(m.parameters(), 3e-3)
    B = 64
    images, words, state = inputs(B)
    with torch.no_grad():  # one observation throughout: its stem features computed once (the
        cached = m.observation_tokens(images, words, state)  # test is about the action flow, not the stem)
    m.observation_tokens = lambda *a: cached
    for _ in range(400):
        sign = torch.randint(0, 2, (B, 1, 1)).float() * 2 - 1
        batch = {"base": images["base"], "wrist": images["wrist"], "words": words, "state": state,
                 "action": 0.5 * sign.expand(B, 2, 5), "action_valid": torch.ones(B, 2, dtype=torch.bool)}
        loss, _ = m(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    a = m.sample(images, words, state, generator=torch.Generator().manual_seed(0))["action"]
    mean = a.mean((1, 2))
    assert 0.2 < (mean > 0).float().mean() < 0.8, "one mode only"
    assert (mean.abs() - 0.5).abs().mean() < 0.15, "samples are not near +-0.5"


def test_loss_falls_when_overfitting_one_batch():
    torch.manual_seed(0)
    m = wam.WorldActionModel(wam.WAMConfig(mode="lawa", vocab=VOCAB, dim=32, heads=2, layers=1))
    images, words, state = inputs(8)
    c = m.cfg
    batch = {"base": images["base"], "wrist": images["wrist"], "words": words, "state": state,
             "future": torch.rand(8, c.video_frames, 3, 64, 64), "future_valid": torch.ones(8, c.video_frames, dtype=torch.bool),
             "latent": torch.randn(8, c.video_frames, c.latent_tokens, c.code_dim),
             "latent_valid": torch.ones(8, c.video_frames, dtype=torch.bool),
             "action": torch.rand(8, c.horizon, 5) * 2 - 1, "action_valid": torch.ones(8, c.horizon, dtype=torch.bool)}
    opt = torch.optim.AdamW(m.parameters(), 3e-3)
    losses = []
    for i in range(150):
        torch.manual_seed(i % 4)  # a few fixed noise draws: a batch that can be memorised
        loss, logs = m(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert set(logs) == {"loss_video", "loss_latent", "loss_action"}
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])


def test_padded_targets_are_masked():
    """Padded targets carry no weight in the loss: an all-padded chunk gives exactly zero."""
    m = model("fast")
    images, words, state = inputs(2)
    batch = {"base": images["base"], "wrist": images["wrist"], "words": words, "state": state,
             "action": torch.rand(2, 8, 5), "action_valid": torch.zeros(2, 8, dtype=torch.bool)}
    loss, logs = m(batch)
    assert loss.item() == 0.0 and logs == {"loss_action": 0.0}
    batch["action_valid"][:, :3] = True
    loss, _ = m(batch)
    assert loss.item() > 0


def _blank_input(monkeypatch):
    """Every flow time 1 and every noise 0: the noisy input is blank (y_tau = 0), so v_hat
    does not depend on the targets and the loss is the plain MSE of v = -y."""
    rand = torch.rand  # inputs() still draws its images from a seeded generator
    monkeypatch.setattr(torch, "randn_like", torch.zeros_like)
    monkeypatch.setattr(torch, "rand", lambda *n, generator=None, device=None:
                        rand(*n, generator=generator) if generator is not None else torch.ones(*n))


@torch.no_grad()
def test_padded_targets_change_nothing_and_the_loss_is_a_mean_over_valid_entries(monkeypatch):
    """On a blank input (_blank_input) padded targets leave the loss bit-equal, and valid
    steps {0, 1, 2} give the mean of the three one-step losses (a normaliser over all
    entries would give their sum)."""
    _blank_input(monkeypatch)
    m = model("fast")
    batch = _batch(m)
    valid = torch.zeros(2, 8, dtype=torch.bool)
    valid[:, :3] = True
    loss = _losses(m, dict(batch, action_valid=valid))["loss_action"]
    moved = batch["action"].clone()
    moved[:, 3:] = 5.0
    assert _losses(m, dict(batch, action=moved, action_valid=valid))["loss_action"] == loss
    singles = []
    for j in range(3):
        one = torch.zeros_like(valid)
        one[:, j] = True
        singles.append(_losses(m, dict(batch, action_valid=one))["loss_action"])
    assert abs(loss - np.mean(singles)) < 1e-6


def test_frozen_encoder_tokens_are_the_pooled_frame_patches():
    """z's token n holds the pixels (in [-1, 1]) of the n-th 8x8 patch, row-major, of the
    2x-pooled frame: undoing the patching gives the pooled frame back."""
    cfg = wam.WAMConfig()
    f = torch.rand(2, 3, 3, 64, 64)
    z = encoders.encode_frames(f, cfg)
    assert z.shape == (2, 3, 16, 192)
    pooled = torch.nn.functional.avg_pool2d(f.flatten(0, 1), 2).view(2, 3, 3, 32, 32)
    back = z.view(6, 4, 4, 8, 8, 3).permute(0, 5, 1, 3, 2, 4).reshape(2, 3, 3, 32, 32)  # (B, T, C, H, W)
    assert torch.allclose((back + 1) / 2, pooled, atol=1e-6)
    token1 = z[0, 0, 1].view(8, 8, 3).permute(2, 0, 1)  # row 0, column 1 of the 4x4 patch grid
    assert torch.allclose(token1, pooled[0, 0, :, :8, 8:16] * 2 - 1, atol=1e-6)


def test_instruction_modulates_the_stem_and_starts_as_identity():
    """FiLM: the named colour changes the image tokens themselves, not only the
    language token; a freshly built model's stem ignores the instruction."""
    images, _, state = inputs()
    red = ["put the red block on the plate"] * 2
    blue = ["put the blue block on the plate"] * 2
    m = model("fast")
    n_img = 2 * m.cfg.frame_tokens
    tok = lambda mm, s: mm.observation_tokens(images, mm.words(s), state)[0][:, :n_img]
    with torch.no_grad():
        assert not torch.allclose(tok(m, red), tok(m, blue), atol=1e-4)
        fresh = wam.WorldActionModel(m.cfg).eval()
        assert torch.equal(tok(fresh, red), tok(fresh, blue))


@torch.no_grad()
def test_a_zero_weight_video_branch_is_not_computed_where_no_branch_reads_it(monkeypatch):
    """lambda_video = 0 in Fast-WAM: the video branch is skipped (no video loss), and the
    action loss is the one a batch without futures gives."""
    _blank_input(monkeypatch)
    m = model("fast", lambda_video=0.0)
    batch = _batch(m)
    loss, logs = m(batch)
    without = m({k: v for k, v in batch.items() if not k.startswith("future")})[1]
    assert set(logs) == {"loss_action"} and logs == without
    assert abs(float(loss) - float((batch["action"] ** 2).mean())) < 1e-6  # v = -y on a blank input


def test_no_proprio_policy_ignores_the_state():
    m = model("fast")  # the default: no proprioception
    images, words, state = inputs()
    g = lambda: torch.Generator().manual_seed(3)
    a = m.sample(images, words, state, generator=g())["action"]
    assert torch.equal(a, m.sample(images, words, state + 5.0, generator=g())["action"])
    with_state = model("fast", use_proprio=True)
    assert not torch.equal(with_state.sample(images, words, state, generator=g())["action"],
                           with_state.sample(images, words, state + 5.0, generator=g())["action"])


def test_model_files_stand_alone():
    """wam.py (with encoders.py) and tokenizer.py load without the simulator or the training code."""
    import subprocess
    import sys
    code = ("import sys, wam, tokenizer; "
            "bad = {'xarm_env', 'mujoco', 'gymnasium', 'train', 'evaluate'} & set(sys.modules); "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert encoders.build_vocabulary(["Open the drawer.", "open, the: DRAWER"]) == ["drawer", "open", "the"]


@torch.no_grad()
def test_actions_depend_on_each_camera():
    """Without the state the images are all a policy has: changing either camera's
    image changes the sampled chunk, in every mode (the same noise otherwise)."""
    images, words, state = inputs()
    g = lambda: torch.Generator().manual_seed(3)
    for mode in wam.MODES:
        m = model(mode)
        a = m.sample(images, words, state, generator=g())["action"]
        assert torch.equal(a, m.sample(images, words, state, generator=g())["action"])
        for cam in ("base", "wrist"):
            other = dict(images, **{cam: torch.rand_like(images[cam])})
            b = m.sample(other, words, state, generator=g())["action"]
            assert (a - b).abs().max() > 1e-4, (mode, cam)


def test_unseen_words_are_dropped_not_embedded():
    """A word outside the training vocabulary has no trained embedding, so it is left out
    of the bag of words: a paraphrase conditions the policy as its known words do."""
    m = model("fast")
    images, _, state = inputs()
    para, known = ["pull the drawer out"] * 2, ["the drawer"] * 2
    assert torch.equal(m.words(para), m.words(known))
    assert m.words(["slide it"]).eq(0).all()  # nothing known: the <null> embedding, as with no text
    with torch.no_grad():
        tok = lambda s: m.observation_tokens(images, m.words(s), state)[0]
        assert torch.equal(tok(para), tok(known))
        assert not torch.equal(tok(para), tok(["open the drawer"] * 2))
