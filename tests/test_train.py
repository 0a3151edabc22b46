"""train.py: end-to-end runs per mode, resume equivalence, signals, NaN guard,
DDP with two CPU processes, bad options."""
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

import data
import evaluate
import files
import tokenizer as tok
import train
import trainer
import wam
from conftest import ROOT, run_script


def test_tiny_end_to_end_per_mode(tiny_runs):
    for mode in ("fast", "joint", "lawa"):
        d = tiny_runs / mode
        for f in ("ckpt.pt", "config.json", "metrics.jsonl", "loss.png"):
            assert (d / f).exists(), (mode, f)
        state = torch.load(d / "ckpt.pt", weights_only=True)  # loads with weights_only
        assert state["done"] and state["step"] == train.DEFAULT_STEPS["tiny"]["policy"]
        cfg = json.load(open(d / "config.json"))
        assert cfg["train"]["mode"] == mode and cfg["wam"]["mode"] == mode
        # config.json records the steps and rate the run used, not the 0 that means "default"
        assert cfg["train"]["steps"] == train.DEFAULT_STEPS["tiny"]["policy"]
        assert cfg["train"]["lr"] == train.DEFAULT_LR["policy"]
        rows = [json.loads(l) for l in open(d / "metrics.jsonl")]
        assert rows and all(np.isfinite(r["loss"]) for r in rows)
        # 6 steps, all in the 100-step warm-up: the last (row 6, index 5) at 6/100 of the peak 1e-3.
        assert train.DEFAULT_STEPS["tiny"]["policy"] == 6 and rows[-1]["step"] == 6
        assert rows[-1]["lr"] == pytest.approx(6e-5)
        if mode == "lawa":
            assert "loss_latent" in rows[-1]
        else:
            assert "loss_latent" not in rows[-1] and "loss_video" in rows[-1]
    for d in ("tokenizer", "video"):
        assert (tiny_runs / d / "ckpt.pt").exists()
    assert (tiny_runs / "tokenizer" / "preview.png").exists()
    tok_rows = [json.loads(l) for l in open(tiny_runs / "tokenizer" / "metrics.jsonl")]
    assert tok_rows[-1]["step"] == 6 and tok_rows[-1]["lr"] == pytest.approx(6e-5)
    # Rebalancing: each pre-training stage gives the robot clips its own share of the samples.
    for stage, share in (("tokenizer", train.TrainConfig.robot_share), ("video", train.TrainConfig.video_robot_share)):
        sources = json.load(open(tiny_runs / stage / "config.json"))["sources"]
        assert "stride" in sources["ego"] and sources["robot"]["weight"] == pytest.approx(share), stage


def test_learning_rate_schedule_known_values():
    """Linear warm-up over 100 steps to the peak, then a cosine down to a tenth of it."""
    assert trainer.lr_at(0, 1000, 1.0) == pytest.approx(0.01)
    assert trainer.lr_at(99, 1000, 1.0) == pytest.approx(1.0)
    assert trainer.lr_at(100, 1000, 1.0) == pytest.approx(1.0)
    assert trainer.lr_at(550, 1000, 2.0) == pytest.approx(2.0 * (0.1 + 0.9 * 0.5))
    assert trainer.lr_at(1000, 1000, 1.0) == pytest.approx(0.1)


def _weights(path, key="model"):
    return torch.load(path, weights_only=True)[key]


def test_resume_gives_the_same_weights(tiny_data, tiny_runs, tmp_path):
    common = ["train.py", "--mode", "fast", "--preset", "tiny", "--data", str(tiny_data), "--runs", str(tiny_runs),
              "--steps", "8", "--ckpt-every", "100", "--log-every", "1"]
    run_script(*common, "--out", str(tmp_path / "straight"))
    run_script(*common, "--out", str(tmp_path / "resumed"), "--stop-after", "3")
    assert torch.load(tmp_path / "resumed" / "ckpt.pt", weights_only=True)["step"] == 3
    run_script(*common, "--out", str(tmp_path / "resumed"))
    for key in ("model", "ema"):  # evaluation loads the EMA weights
        a, b = _weights(tmp_path / "straight" / "ckpt.pt", key), _weights(tmp_path / "resumed" / "ckpt.pt", key)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), key
    rows = {d: [json.loads(l) for l in open(tmp_path / d / "metrics.jsonl")] for d in ("straight", "resumed")}
    assert [r["step"] for r in rows["resumed"]] == list(range(1, 9))  # every step once: none lost or repeated
    assert [r["loss"] for r in rows["resumed"]] == pytest.approx([r["loss"] for r in rows["straight"]])


def test_sigterm_checkpoints_and_resumes(tiny_data, tiny_runs, tmp_path):
    out = tmp_path / "sig"
    cmd = [sys.executable, "train.py", "--mode", "fast", "--preset", "tiny", "--data", str(tiny_data), "--runs",
           str(tiny_runs), "--steps", "100000", "--out", str(out), "--log-every", "1"]
    log = open(tmp_path / "sig.log", "w")  # not a pipe: a full pipe would block the child
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=log)
    deadline = time.time() + 120
    while not (out / "metrics.jsonl").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    assert p.wait(60) == 130
    state = torch.load(out / "ckpt.pt", weights_only=True)
    k = state["step"]
    assert 0 < k < 100000 and not state["done"]
    assert not list(out.glob("*.tmp*"))  # nothing half-written
    before = [json.loads(l) for l in open(out / "metrics.jsonl")][:k]
    # The same command resumes from step k (here stopping two steps later): steps 1..k kept as
    # they were (not trained again), k+1 and k+2 added, every step logged once.
    run_script(*cmd[1:], "--stop-after", str(k + 2))
    assert torch.load(out / "ckpt.pt", weights_only=True)["step"] == k + 2
    rows = [json.loads(l) for l in open(out / "metrics.jsonl")]
    assert [r["step"] for r in rows] == list(range(1, k + 3)) and rows[:k] == before


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    cfg = train.TrainConfig(out=str(tmp_path), ckpt_every=2, resume=False)
    model = torch.nn.Linear(2, 1)
    t = trainer.Trainer(cfg, model, str(tmp_path), 1e-3)
    calls = {"n": 0}

    def batch_fn(step, rng):
        calls["n"] += 1
        x = torch.ones(1, 2)
        loss = model(x).sum() ** 2
        return (loss * float("nan") if step >= 4 else loss), {}

    with pytest.raises(FloatingPointError, match="last good checkpoint"):
        t.fit(10, batch_fn, "nan test")
    state = files.load_checkpoint(str(tmp_path / "ckpt.pt"))
    assert state["step"] == 4 and all(torch.isfinite(v).all() for v in state["model"].values())


def test_torchrun_two_cpu_processes(tiny_data, tiny_runs, tmp_path):
    """Two DDP processes train one run: it finishes, and rank 0 alone writes its log (every step once)."""
    with socket.socket() as sock:  # a free port: concurrent test runs must not collide
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    p = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
                        str(port), "train.py", "--mode", "fast", "--preset", "tiny", "--data", str(tiny_data),
                        "--runs", str(tiny_runs), "--out", str(tmp_path / "ddp"), "--log-every", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert torch.load(tmp_path / "ddp" / "ckpt.pt", weights_only=True)["done"]
    steps = [json.loads(l)["step"] for l in open(tmp_path / "ddp" / "metrics.jsonl")]
    assert steps == list(range(1, train.DEFAULT_STEPS["tiny"]["policy"] + 1))


@pytest.mark.parametrize("args,message", [
    (["--mode", "slow"], "unknown --mode"),
    (["--data-fraction", "0"], "--data-fraction must be in (0, 1]"),
    (["--data-fraction=1.5"], "--data-fraction must be in (0, 1]"),
    (["--stage", "everything"], "unknown --stage"),
    (["--lr=-1"], "--lr must be >= 0"),
    (["--tau-shift-action", "0"], "--tau-shift-action must be > 0"),
    (["--tau-shift-latent=-1"], "--tau-shift-latent must be > 0"),
    (["--codebook-size", "1"], "--codebook-size must be >= 2"),
    (["--refresh-threshold", "1"], "--refresh-threshold must be in [0, 1)"),
    (["--aux", "depth"], "unknown --aux"),
    (["--steps", "many"], "invalid int value"),
    (["--video-share", "0"], "--video-share must be in (0, 1]"),
    (["--video-share=1.5"], "--video-share must be in (0, 1]"),
    (["--stem-widths", "16,32"], "--stem-widths must be three multiples of 8"),
    (["--stem-widths", "16,x,64"], "expected comma-separated integers"),
    (["--robot-share", "1.5"], "--robot-share must be in [0, 1]"),
    (["--video-robot-share=-0.1"], "--video-robot-share must be in [0, 1]"),
    (["--seed=-1"], "--seed must be >= 0"),
])
def test_bad_options_fail_with_one_clear_line(args, message, capsys):
    with pytest.raises(SystemExit) as e:
        train.parse_config(args)
    assert e.value.code == 2 and message in capsys.readouterr().err.strip().splitlines()[-1]


def test_bad_option_from_the_command_line():
    p = run_script("train.py", "--mode", "slow", check=False)
    assert p.returncode == 2 and "unknown --mode" in p.stderr.strip().splitlines()[-1]


def test_lawa_without_data_for_its_tokenizer_fails_with_one_line(tmp_path):
    p = run_script("train.py", "--mode", "lawa", "--preset", "tiny", "--data", str(tmp_path / "nothing"),
                   "--runs", str(tmp_path / "runs"), "--episodes-per-task", "0", "--no-ego", check=False)
    last = p.stderr.strip().splitlines()[-1]
    assert p.returncode == 1 and last.startswith("error:") and "--episodes-per-task" in last


def test_demos_of_an_older_benchmark_fail_with_one_line(tmp_path):
    """A data/robot collected by an older benchmark (other scenes or expert) is not silently trained on."""
    (tmp_path / "old" / "robot").mkdir(parents=True)
    (tmp_path / "old" / "robot" / "info.json").write_text(json.dumps({"fps": 10, "episodes": 8}))
    p = run_script("train.py", "--mode", "fast", "--preset", "tiny", "--data", str(tmp_path / "old"),
                   "--runs", str(tmp_path / "runs"), "--no-ego", check=False)
    last = p.stderr.strip().splitlines()[-1]
    assert p.returncode == 1 and last.startswith("error:") and "version None" in last and "delete" in last


def test_boolean_flags_mean_what_they_say():
    """--no-ego must mean no ego (argparse's BooleanOptionalAction reads any --no-... as False)."""
    cfg = train.parse_config(["--no-ego", "--no-video-pretrain", "--no-resume"])
    assert cfg.no_ego and cfg.no_video_pretrain and not cfg.resume
    cfg = train.parse_config([])
    assert not cfg.no_ego and not cfg.no_video_pretrain and cfg.resume


def test_help_is_the_dataclass_comments():
    """--help gives every field its comment, continuation lines included."""
    text = {f.name: train.field_comments(train.TrainConfig).get(f.name) for f in dataclasses.fields(train.TrainConfig)}
    assert all(text.values()), [k for k, v in text.items() if not v]
    assert text["robot_share"].startswith("share of robot clips") and text["robot_share"].endswith("out of the codes)")
    p = run_script("train.py", "--help")
    short = " ".join(p.stdout.split())
    assert "fraction of demos per task for the policy (few-shot: 0.1)" in short
    assert short.count(" --") <= 25 and "--codebook-size" not in short  # the model settings wait for --help-advanced
    # There, the model flags' help is their model config's comment.
    full = " ".join(run_script("train.py", "--help-advanced").stdout.split())
    assert "a code whose usage share falls below this is refreshed" in full and "--codebook-size" in full


def test_equals_syntax_and_data_fraction():
    cfg = train.parse_config(["--mode=joint", "--data-fraction=0.1"])
    assert cfg.mode == "joint" and cfg.data_fraction == 0.1
    eps = [{"task": np.array([t])} for t in ["a"] * 10 + ["b"] * 20]
    picked = data.select_demos(eps, 0.1)
    assert [str(e["task"][0]) for e in picked] == ["a"] + ["b"] * 2


def test_flow_time_shifts_reach_their_branches():
    """--tau-shift-action and --tau-shift-latent set their own branch's shift; the video
    branch keeps its own."""
    _, w = train.model_configs(train.parse_config(["--tau-shift-latent", "1"]), [])
    assert (w.tau_shift_latent, w.tau_shift_action, w.tau_shift_video) == (1.0, 10.0, wam.WAMConfig.tau_shift_video)
    _, w = train.model_configs(train.parse_config(["--tau-shift-action", "3"]), [])
    assert (w.tau_shift_latent, w.tau_shift_action) == (10.0, 3.0)


def test_model_flags_reach_their_configs_and_run_names():
    """Each model flag lands in the nested config it names, and nothing else moves;
    make_config (the study's entry) routes the same names."""
    cfg = train.parse_config(["--aux", "flow", "--aux-grad", "1", "--refresh-threshold", "0.005", "--use-proprio",
                              "--lambda-latent", "2", "--mode", "joint"])
    t, w = train.model_configs(cfg, ["word"])
    assert (t.aux, t.aux_grad, t.refresh_threshold) == ("flow", 1.0, 0.005)
    assert (w.use_proprio, w.lambda_latent, w.mode, w.vocab) == (True, 2.0, "joint", ["word"])
    assert train.tokenizer_name(cfg) == "tokenizer_rt0.005_flow_grad1"
    assert train.make_config(aux="flow", aux_grad=1.0, refresh_threshold=0.005, use_proprio=True, lambda_latent=2.0,
                             mode="joint") == cfg
    default_t, default_w = train.model_configs(train.parse_config([]), ["word"])
    assert default_t == tok.TokenizerConfig() and default_w.lambda_latent == wam.WAMConfig.lambda_latent


def test_a_policy_that_does_not_fit_the_tokenizers_clips_fails_with_one_line():
    """The chunk's shape is the tokenizer's: a WAMConfig whose horizon or latent tokens
    disagree with the clips is named, not silently overwritten."""
    cfg = train.parse_config([])
    for field, value in (("horizon", 6), ("latent_tokens", 2)):
        wrong = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, **{field: value}))
        with pytest.raises(ValueError, match=f"does not fit the tokenizer's: {field} {value} "):
            train.model_configs(wrong, [])
    t, w = train.model_configs(cfg, [])
    assert w.horizon == t.robot_stride * (t.clip_frames - 1) and w.latent_tokens == t.latent_tokens


def test_codebook_size_reaches_the_tokenizer_and_names_its_run():
    """--codebook-size K builds a tokenizer of K codes in runs/tokenizer_kK, where a lawa
    policy of the same K looks for it; the default K keeps runs/tokenizer."""
    cfg = train.parse_config(["--mode", "lawa", "--codebook-size", "32"])
    tcfg, _ = train.model_configs(cfg, [])
    assert tcfg.codebook_size == 32 and train.tokenizer_name(cfg) == "tokenizer_k32"
    assert train.tokenizer_name(train.parse_config([])) == "tokenizer"
    # A robot share other than the default names its run too (the video expert's its own).
    assert train.tokenizer_name(train.parse_config(["--robot-share", "0.2"])) == "tokenizer_rs0.2"
    assert train.video_name(train.parse_config(["--robot-share", "0.2"])) == "video"
    assert train.video_name(train.parse_config(["--video-robot-share", "0.5"])) == "video_rs0.5"


def test_policy_samples_line_up_in_time():
    """A sample at step t holds o_t with a_t..a_{t+H-1}, the futures o_{t+s}, o_{t+2s}, ...
    and the latents of the clip that starts at o_t, clamped at the episode's end.
    Every array of the episode carries its own step index, so a shifted index shows."""
    import wam
    wcfg = wam.WAMConfig()
    H, s, F_ = wcfg.horizon, wcfg.video_stride, wcfg.video_frames
    T = 13
    steps = np.arange(T)
    img = np.broadcast_to(steps.astype(np.uint8)[:, None, None, None], (T, 64, 64, 3)).copy()
    ep = {"observation.images.base": img, "observation.images.wrist": img + 100,
          "observation.state": np.repeat(steps[:, None], 17, 1).astype(np.float32),
          "action": np.repeat(steps[:, None], 5, 1).astype(np.float32),
          "language_instruction": np.array(["open the drawer"] * T)}

    class Tokenizer:  # the latent of a transition is the index of the frame it starts from
        def encode(self, frames, kind="code"):
            first = (frames[:, :-1].mean((2, 3, 4)) * 255).round()
            return None, first[..., None, None].expand(-1, -1, 2, 3)

    latents = data.latent_targets(Tokenizer(), [ep], wcfg)
    batch = data.PolicyData([ep], wcfg, latents).sample(np.random.default_rng(0), 64)
    ts = (batch["base"].mean((1, 2, 3)) * 255).round().long().tolist()
    assert set(ts) == set(range(T))
    for i, t in enumerate(ts):
        assert (batch["wrist"][i] * 255).round().eq(t + 100).all() and batch["state"][i].eq(t).all()
        a = np.arange(t, t + H)
        assert batch["action"][i, :, 0].tolist() == np.minimum(a, T - 1).tolist()
        assert batch["action_valid"][i].tolist() == (a <= T - 1).tolist()
        fut = t + s * np.arange(1, F_ + 1)
        assert (batch["future"][i].mean((1, 2, 3)) * 255).round().tolist() == np.minimum(fut, T - 1).tolist()
        assert batch["future_valid"][i].tolist() == (fut <= T - 1).tolist()
        assert batch["latent"][i, :, 0, 0].tolist() == np.minimum(t + s * np.arange(F_), T - 1).tolist()
        assert batch["latent_valid"][i].tolist() == (fut <= T - 1).tolist()


def test_the_ema_checkpoint_carries_the_normalisation(tiny_runs):
    """Evaluation loads the EMA weights: they must hold the demos' state and latent
    statistics, not the zeros and ones the model starts with."""
    state = torch.load(tiny_runs / "lawa" / "ckpt.pt", weights_only=True)
    for k in ("state_mean", "state_std", "latent_mean", "latent_std"):
        assert torch.equal(state["ema"][k], state["model"][k]), k
    assert state["ema"]["state_mean"].abs().sum() > 0 and not torch.equal(state["ema"]["state_std"], torch.ones(17))
    assert state["ema"]["latent_mean"].abs().sum() > 0


def test_no_code_refresh_after_the_last_step():
    due = [s for s in range(1, 1201) if train.refresh_due(s, 1200, 100)]
    assert due == list(range(100, 1200, 100))  # 11 refreshes; none at step 1200, after the last update


def test_a_policys_tokenizer_is_found_beside_it(tmp_path, monkeypatch):
    """A lawa checkpoint records its tokenizer as runs/<tokenizer run>/ckpt.pt, relative to
    where it was trained; read from elsewhere (another working directory, the runs moved),
    the tokenizer beside the policy is the one found, not a stale one under the cwd."""
    moved = tmp_path / "moved"
    (moved / "lawa").mkdir(parents=True)
    (moved / "tokenizer_k32").mkdir()
    (moved / "tokenizer_k32" / "ckpt.pt").write_bytes(b"")
    stale = tmp_path / "cwd" / "runs" / "tokenizer_k32"
    stale.mkdir(parents=True)
    (stale / "ckpt.pt").write_bytes(b"")
    monkeypatch.chdir(tmp_path / "cwd")
    state = {"tokenizer": "runs/tokenizer_k32/ckpt.pt"}
    assert evaluate.policy_tokenizer(str(moved / "lawa" / "ckpt.pt"), state) == str(moved / "tokenizer_k32" / "ckpt.pt")
    (moved / "tokenizer_k32" / "ckpt.pt").unlink()  # no sibling: the recorded path
    assert evaluate.policy_tokenizer(str(moved / "lawa" / "ckpt.pt"), state) == "runs/tokenizer_k32/ckpt.pt"
    with pytest.raises(ValueError, match="records no tokenizer"):
        evaluate.policy_tokenizer(str(moved / "lawa" / "ckpt.pt"), {})


def test_latent_pretraining_trains_the_latent_expert_alone_and_starts_the_policy(tiny_data, tiny_runs, tmp_path):
    """--latent-pretrain: the stage changes only the latent expert (the video expert it reads
    o_t through is the pre-trained one, bit for bit), its targets' normalisation is the
    pre-training mix's, and the policy starts from both: before any policy step its latent
    expert is the pre-trained one, and the policy records where it came from."""
    runs = tmp_path / "runs"
    runs.mkdir()
    for stage in ("tokenizer", "video"):  # reuse the session's tiny tokenizer and video expert
        (runs / stage).symlink_to(tiny_runs / stage)
    common = ["train.py", "--mode", "lawa", "--preset", "tiny", "--data", str(tiny_data), "--runs", str(runs)]
    run_script(*common, "--stage", "latent")
    run_script(*common, "--latent-pretrain", "--stop-after", "1")  # one policy step from it
    pre = files.load_checkpoint(str(runs / "latent" / "ckpt.pt"))
    video = files.load_checkpoint(str(tiny_runs / "video" / "ckpt.pt"))["model"]
    assert pre["done"]
    torch.manual_seed(0)  # the stage's initialisation (seed 0), before the video expert is loaded
    init = wam.WorldActionModel(wam.WAMConfig(**pre["config"])).state_dict()

    def latent_part(k):
        return train.expert_part(k, "latent")

    for k, v in pre["model"].items():
        if k in ("latent_mean", "latent_std"):
            continue
        if k.startswith("video_") or ".experts.video." in k or k.startswith("time_mlp.video."):
            assert torch.equal(v, video[k]), k  # the pre-trained video expert, frozen
        elif not latent_part(k):
            assert torch.equal(v, init[k]), k  # the action expert and the rest: untouched
    assert any(not torch.equal(v, init[k]) for k, v in pre["model"].items() if latent_part(k))  # it learned
    assert not torch.equal(pre["model"]["latent_std"], torch.ones_like(pre["model"]["latent_std"]))
    model = wam.WorldActionModel(wam.WAMConfig(**pre["config"]))
    fresh = {k: v.clone() for k, v in model.state_dict().items()}
    assert train.load_expert(model, str(runs / "latent" / "ckpt.pt"), "latent") > 0
    for k, v in model.state_dict().items():
        is_latent = latent_part(k) or k in ("latent_mean", "latent_std")
        assert torch.equal(v, pre["model"][k]) if is_latent else torch.equal(v, fresh[k]), k
    policy = files.load_checkpoint(str(runs / "lawa" / "ckpt.pt"))
    assert policy["latent_pretrain"].endswith(os.path.join("latent", "ckpt.pt"))
    assert torch.equal(policy["model"]["latent_mean"], pre["model"]["latent_mean"])  # kept, not recomputed


def test_the_full_preset_trains_more_passes_into_its_own_directory():
    """--preset full: the policy's steps the learning curve asks for, the same pre-training
    as the default (its tokenizer and video expert are shared), policies under runs/full/."""
    full, default = train.parse_config(["--preset", "full"]), train.parse_config([])
    assert train.DEFAULT_STEPS["full"]["policy"] > train.DEFAULT_STEPS["default"]["policy"]
    for stage in ("tokenizer", "video", "latent"):
        assert train.DEFAULT_STEPS["full"][stage] == train.DEFAULT_STEPS["default"][stage]
    assert train.run_dir(full) == os.path.join("runs", "full", "lawa") and train.run_dir(default) == os.path.join("runs", "lawa")
    tokenizer = dataclasses.replace(full, stage="tokenizer")
    assert train.run_dir(tokenizer) == train.run_dir(dataclasses.replace(default, stage="tokenizer"))
