"""evaluate.py: every option on tiny checkpoints, in subprocesses; the interval
arithmetic; the latency harness."""
import json
import os

import cv2
import numpy as np
import pytest
import torch

import evaluate
import experts
import files
from experiments import figure4, hand_off, heading, latency, learning_curve, study, target_kinds, tokenizer_probe
import stats
import tokenizer
import wam
import scene
import xarm_env
from conftest import run_script


def test_wilson_interval():
    lo, hi = stats.wilson_interval(5, 10)
    assert abs(lo - 0.2366) < 1e-3 and abs(hi - 0.7634) < 1e-3
    lo, hi = stats.wilson_interval(0, 20)
    assert lo == 0 and abs(hi - 0.1611) < 1e-3
    lo, hi = stats.wilson_interval(20, 20)
    assert hi == 1 and abs(lo - 0.8389) < 1e-3


def test_latency_harness_measures_what_it_says(monkeypatch):
    """On a simulated clock (a loaded machine cannot disturb it): the median of the
    timed calls, the slow warm-up calls and a stray outlier left out, calls interleaved."""
    clock, calls = [0.0], []
    monkeypatch.setattr(latency.time, "perf_counter", lambda: clock[0])

    def fn(name, seconds):
        def call():
            calls.append(name)
            n = calls.count(name)
            clock[0] += seconds * (50 if n <= 2 else 20 if n == 7 else 1)  # 2 slow warm-ups, one outlier
        return call
    res = latency.measure_latency({"a": fn("a", 0.01), "b": fn("b", 0.03)}, n=10, warmup=2)
    assert res == {"a": pytest.approx(10.0), "b": pytest.approx(30.0)}
    assert calls == ["a", "b"] * 12  # round-robin: a drifting machine affects both alike


def test_latency_compiled_row_leaves_the_models_eager(monkeypatch):
    """Table 5 loads each policy once for all its rows; a compiled row must not leak its
    compiled denoising step into the rows timed after it."""
    models, source = latency.latency_models("/nonexistent")
    assert set(source) == set(wam.MODES) and set(source.values()) == {"random init"}
    compiled = []
    monkeypatch.setattr(latency.torch, "compile", lambda fn, **kw: compiled.append(fn) or fn)
    res = latency.latency(models, n=1, batch=1, compiled=True)
    assert len(compiled) == 3 and "fast_gflop" not in res and res["lawa_ms"] > 0
    assert all("denoise_step" not in m.__dict__ for m in models.values())


def _last_json(p):
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_success_table_outputs_and_determinism(tiny_runs, tmp_path):
    args = ["evaluate.py", "--runs", str(tiny_runs), "--episodes", "1", "--tasks", "pick_place", "--json"]
    p = run_script(*args, "--out", str(tmp_path / "a"))
    res = _last_json(p)
    assert set(res) == {"fast", "joint", "lawa"} and set(res["lawa"]) == {"average", "pick_place"}
    info = json.load(open(tmp_path / "a" / "eval_info.json"))
    assert {"mode", "task", "seed", "success", "steps"} <= set(info["per_episode"][0])
    assert info["per_episode"][0]["seed"] >= 1_000_000  # disjoint from training seeds
    for f in ("results.md", "success.png"):
        assert (tmp_path / "a" / f).exists()
    vids = list((tmp_path / "a" / "videos").glob("*.mp4"))
    assert len(vids) == 3
    cap = cv2.VideoCapture(str(vids[0]))
    assert cap.read()[0] and cap.get(cv2.CAP_PROP_FRAME_COUNT) > 1
    still = cv2.imread(str(vids[0])[:-4] + ".png")  # six frames (base | wrist, 64 x 128 each) at 2x
    assert still is not None and still.shape == (128, 2 * (6 * 128 + 5 * 2), 3)
    run_script(*args, "--out", str(tmp_path / "b"), "--videos", "0", "--workers", "0")  # in-process envs, same records
    a = json.load(open(tmp_path / "a" / "eval_info.json"))["per_episode"]
    b = json.load(open(tmp_path / "b" / "eval_info.json"))["per_episode"]
    assert a == b


def test_latency_option(tmp_path):
    p = run_script("experiments/latency.py", "--chunks", "5", "--batch", "2", "--runs", "/nonexistent", "--json",
                   "--out", str(tmp_path))
    res = _last_json(p)
    assert set(res) == {"b1", "b2"}
    keys = {f"{m}_{u}" for m in ("fast", "joint", "lawa") for u in ("ms", "gflop", "obs_ms", "step_ms", "step_ops")}
    assert set(res["b1"]) == keys | {"lawa_joint", "lawa_fast"} | {f"{m}_ms_per_env" for m in ("fast", "joint", "lawa")}
    for m in ("fast", "joint", "lawa"):  # a chunk for two environments, per environment
        assert res["b2"][f"{m}_ms_per_env"] == pytest.approx(res["b2"][f"{m}_ms"] / 2)
        assert res["b1"][f"{m}_ms_per_env"] == res["b1"][f"{m}_ms"]
    assert all(res["b1"][k] > 0 for k in keys - {f"{m}_step_ms" for m in ("fast", "joint", "lawa")})
    # Operators per denoising step: two experts per layer (joint, lawa) launch more than one (fast).
    assert res["b1"]["fast_step_ops"] < res["b1"]["lawa_step_ops"] and res["b1"]["fast_step_ops"] < res["b1"]["joint_step_ops"]
    assert res["b2"]["lawa_step_ops"] == res["b1"]["lawa_step_ops"]  # the batch does not change the operators
    for m in ("fast", "joint", "lawa"):  # two environments at once: twice the compute of one
        assert res["b2"][f"{m}_gflop"] == pytest.approx(2 * res["b1"][f"{m}_gflop"], rel=1e-6)
    # Compute does not depend on the machine: imagining latents costs less than imagining video.
    r = res["b1"]
    assert r["fast_gflop"] < r["lawa_gflop"] < r["joint_gflop"]
    assert r["lawa_joint"] == pytest.approx(r["lawa_ms"] / r["joint_ms"])


def test_perturb_and_interventions(tiny_runs, tmp_path):
    p = run_script("evaluate.py", "--runs", str(tiny_runs), "--episodes", "1", "--tasks", "drawer", "--modes",
                   "fast,lawa", "--perturb", "camera,language", "--json", "--out", str(tmp_path), "--workers", "0")
    res = _last_json(p)
    assert set(res["lawa"]) == {"camera", "language", "total"}
    # The perturbation reached the env: the same seed's first frame moves with the camera
    # and not with the instruction.
    first = {}
    for x in ("camera", "language"):
        path = tmp_path / "videos" / f"lawa_drawer_{x}_seed{xarm_env.EVAL_SEED_OFFSET}.mp4"
        ok, first[x] = cv2.VideoCapture(str(path)).read()
        assert ok, f"no video of the {x} rollout at {path}"
    base = slice(0, first["camera"].shape[1] // 2)  # the base camera's half of the frame
    assert np.abs(first["camera"][:, base].astype(int) - first["language"][:, base]).mean() > 5
    p = run_script("evaluate.py", "--runs", str(tiny_runs), "--episodes", "2", "--tasks", "drawer",
                   "--latent-intervention", "all", "--json", "--out", str(tmp_path), "--workers", "0")
    rows_named = ("unperturbed",) + evaluate.INTERVENTIONS
    assert set(_last_json(p)) == set(rows_named)
    info = json.load(open(tmp_path / ("intervention_" + "_".join(evaluate.INTERVENTIONS) + "_info.json")))
    rows = {(r["intervention"], r["seed"]): r for r in info["per_episode"]}
    seeds = [xarm_env.EVAL_SEED_OFFSET + i for i in range(2)]
    assert set(rows) == {(k, s) for k in rows_named for s in seeds}
    # The hooks changed what the policy did (dropped, the unperturbed episodes would repeat);
    # the tiny policy's actions hardly read a latent, so the oracle shows itself by its look-ahead.
    for k in ("gaussian", "shuffle"):
        assert any(rows[k, s]["end_mm"] != rows["unperturbed", s]["end_mm"] for s in seeds), k
    assert info["timing"]["oracle_s"] > 0
    p = run_script("evaluate.py", "--runs", str(tiny_runs), "--latent-intervention", "gaussian,sideways", check=False)
    assert p.returncode == 2 and "unknown latent intervention 'sideways'" in p.stderr


def test_imagine_and_tokenizer(tiny_runs, tiny_data, tmp_path):
    p = run_script("experiments/figure4.py", "--runs", str(tiny_runs), "--tasks", "pick_place", "--out",
                   str(tmp_path / "imagine"))
    assert (tmp_path / "imagine" / "imagine_pick_place.mp4").exists()
    assert (tmp_path / "imagine" / "attention.png").exists()
    import cv2
    still = cv2.imread(str(tmp_path / "imagine" / "imagine_pick_place.png"))  # rows real / imagined / mask
    assert still is not None and still.shape[0] == 2 * 3 * 64
    p = run_script("experiments/tokenizer_probe.py", "--runs", str(tiny_runs), "--data", str(tiny_data), "--json",
                   "--out", str(tmp_path))
    res = _last_json(p)
    keys = {"l1_true", "l1_shuffled", "l1_copy", "mask_iou", "mask_iou_copy", "code_usage", "perplexity"}
    probe = {f"action_probe{k}_{m}" for k in ("", "_continuous", "_untrained", "_pixels") for m in ("r2", "r2_xyz", "gripper_acc")}
    codes = {"code_persistence", "code_persistence_chance", "code_cosine_next", "code_cosine_chance",
             "code_from_state_acc", "code_from_state_sampled", "code_from_motion_acc", "code_majority_acc"}
    assert keys | probe | codes | {"sources", "action_probe_gripper_majority"} == set(res)
    assert all(keys == set(r) for r in res["sources"].values()) and set(res["sources"]) == {"robot", "ego"}


def test_latent_use_diagnostic(tiny_runs, tmp_path):
    """experiments/latent_use.py: the variants show what they name (the true latents
    clean, another sample's, noise as noise), the tau-bin losses separate a clean from a
    noised intention, and the script writes one row per task."""
    import train
    from experiments import latent_use
    # A LAWA whose adaLN gates are not near zero (as they are after a few tiny training
    # steps), so that every input can move the chunk.
    _, wcfg = train.model_configs(train.TrainConfig(mode="lawa", preset="tiny"), train.instruction_vocabulary())
    torch.manual_seed(0)
    lawa = wam.WorldActionModel(wcfg).eval()
    with torch.no_grad():
        for p in lawa.parameters():
            p.add_(0.05 * torch.randn_like(p))
    eps, picks = latent_use.expert_samples("drawer", 1, lawa.cfg.horizon)
    images, words, st, target = latent_use.batch_inputs(lawa, eps, picks[:4])
    own = lawa.sample(images, words, st, generator=torch.Generator().manual_seed(3))
    latent = torch.randn(4, lawa.cfg.video_frames * lawa.cfg.latent_tokens, lawa.cfg.code_dim)
    runs = {v: latent_use.lawa_actions(lawa, (images, words, st), v, latent, torch.Generator().manual_seed(3))
            for v in latent_use.VARIANTS}
    assert torch.equal(runs["imagined"][0], own["action"]) and target.shape == own["action"].shape
    # One latent tensor shown clean (oracle, shuffled: the caller picks which) or as noise (tau = 1).
    assert torch.equal(runs["oracle"][0], runs["shuffled"][0])
    assert not torch.allclose(runs["noise"][0], runs["oracle"][0], atol=1e-4)
    assert not torch.allclose(runs["oracle"][0], own["action"], atol=1e-4)
    imagined = runs["imagined"][1] * lawa.latent_std + lawa.latent_mean
    assert torch.allclose(imagined, own["latent"].flatten(1, 2), atol=1e-5)
    # tau_bin_losses on a stand-in expert whose velocities are exact where its inputs
    # say so: the latent's always, the action's only beside the clean true latent.
    truth = {"latent": latent, "action": target}

    def denoise_step(y, cache, taus):
        v = {"latent": (y["latent"] - latent) / taus["latent"].clamp(min=1e-6).view(-1, 1, 1)}
        clean = bool((taus["latent"] == 0).all()) and torch.equal(y["latent"], latent)
        v["action"] = (y["action"] - target) / taus["action"].view(-1, 1, 1) if clean else torch.zeros_like(target)
        return v, None
    stand_in = type("StandIn", (), {"denoise_step": staticmethod(denoise_step)})()
    bins = latent_use.tau_bin_losses(stand_in, None, truth["latent"], truth["action"], torch.Generator().manual_seed(0))
    for tau, row in bins.items():
        assert row["latent"] == pytest.approx(0, abs=1e-8) and row["action_clean"] == pytest.approx(0, abs=1e-8)
        assert row["action"] > 0.5 and row["action_noise"] > 0.5, tau  # v = eps - a, not predicted: ~E|eps - a|^2
    tok = tokenizer.LatentActionTokenizer(train.model_configs(train.TrainConfig(preset="tiny"), [])[0])
    codes = tok.nsvq.codes()
    idx = torch.randint(0, len(codes), latent.shape[:2], generator=torch.Generator().manual_seed(0))
    norm = lambda c: (c - lawa.latent_mean) / lawa.latent_std
    assert latent_use.code_accuracy(lawa, tok, norm(codes[idx]), idx) == 1.0
    assert latent_use.code_accuracy(lawa, tok, norm(codes[(idx + 1) % len(codes)]), idx) == 0.0
    units = type("Units", (), {"latent_std": torch.full((4,), 2.0), "latent_mean": torch.zeros(4)})
    a = torch.randn(3, 5, 4)
    assert latent_use.cosine(units, a, a) == pytest.approx(1) and latent_use.cosine(units, a, -a) == pytest.approx(-1)
    # Position 0 holds codes 2, 2, 5 and position 1 codes 1, 3, 3: the majority scores (2/3 + 2/3) / 2.
    assert latent_use.majority_accuracy(torch.tensor([[2, 1], [2, 3], [5, 3]])) == pytest.approx(2 / 3)
    run_script("experiments/latent_use.py", "--runs", str(tiny_runs), "--tasks", "drawer", "--episodes", "1",
               "--samples", "1", "--out", str(tmp_path))
    res = json.load(open(tmp_path / "latent_use.json"))
    assert set(res) == {"drawer"}
    columns = {"fast", "joint", "code_imagined", "code_shuffled", "code_majority", "cos_imagined", "cos_shuffled",
               "tau_bins"}
    assert columns | {f"lawa_{v}" for v in latent_use.VARIANTS} <= set(res["drawer"])
    assert -1 <= res["drawer"]["cos_imagined"] <= 1 and -1 <= res["drawer"]["cos_shuffled"] <= 1
    assert set(res["drawer"]["tau_bins"]) == {str(t) for t in latent_use.TAU_BINS}


def test_target_kinds_repeatability_and_probe(tiny_runs, tiny_data, tmp_path):
    """Noise-free redraws are the same clip: every kind repeats exactly, and the continuous
    one finds its own redraw; with the demos' noise the script writes both kinds' scores."""
    tokenizer = tok_from(tiny_runs)
    rep = target_kinds.repeatability(tokenizer, ["drawer"], [xarm_env.EVAL_SEED_OFFSET + i for i in range(3)], noise=0.0)
    for kind in target_kinds.KINDS:
        assert rep["drawer"][kind]["same"] == pytest.approx([1.0] * 4)
    assert rep["drawer"]["h"]["retrieval"] == [1.0] * 4  # continuous: three layouts, three distinct targets
    run_script("experiments/target_kinds.py", "--runs", str(tiny_runs), "--data", str(tiny_data), "--tasks", "drawer",
               "--seeds", "2", "--probe-demos", "2", "--out", str(tmp_path))
    res = json.load(open(tmp_path / "target_kinds.json"))
    assert set(res["repeatability"]["drawer"]) == set(target_kinds.KINDS) == set(res["probe_r2"])


def tok_from(runs):
    return tokenizer.LatentActionTokenizer.from_checkpoint(str(runs / "tokenizer" / "ckpt.pt"))


def _probe_episodes(n=20, T=30, seed=0):
    """Synthetic demos: random executed actions, integrated into the commanded pose
    (its yaw starting near pi, so it wraps to -pi); recorded labels that differ from
    them (as with the demos' noise and fumbles); a gripper command that closes once
    mid-episode."""
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n):
        executed = rng.uniform(-1, 1, (T, 4))
        pose = np.zeros((T, 4))
        pose[1:] = np.cumsum(executed[:-1], 0) * tokenizer_probe.PROBE_ACTION_SCALE
        yaw0 = np.pi - 0.1
        pose[:, 3] = (pose[:, 3] + yaw0 + np.pi) % (2 * np.pi) - np.pi  # reported in [-pi, pi)
        state = np.zeros((T, xarm_env.STATE_DIM), np.float32)
        state[:, xarm_env.STATE_COMMAND_POSE] = pose
        state[T // 2:, xarm_env.STATE_GRIPPER_COMMAND] = 1.0
        labels = np.concatenate([executed + rng.normal(0, 1, (T, 4)), np.zeros((T, 1))], 1)
        eps.append({"task": np.array(["a" if i % 2 else "b"] * T), "action": labels.astype(np.float32),
                    "observation.state": state, "executed": executed})
    return eps


def test_action_probe_scores_known_answers():
    """Features that are the summed executed actions (and the gripper's change) score R^2 1
    (yaw included, across the wrap at pi) and accuracy 1; the recorded labels' sums score
    less; features of pure noise score R^2 about 0 on held-out demos."""
    stride, eps = 2, _probe_episodes()

    def summed(key):
        def features(ep):
            ts = np.arange(0, len(ep["action"]) - stride, tokenizer_probe.PROBE_EVERY)
            moved = np.stack([ep[key][t:t + stride, :4].sum(0) for t in ts])
            grip = ep["observation.state"][:, xarm_env.STATE_GRIPPER_COMMAND]
            closes = (grip[ts + stride] > grip[ts])[:, None]
            return np.concatenate([moved, closes], 1), ts
        return features

    truth = summed("executed")
    exact = tokenizer_probe.action_probe(eps, truth, stride, ridge=1e-6)
    assert exact["r2"] == pytest.approx(1, abs=1e-4) and exact["gripper_acc"] == 1.0
    assert exact["r2_yaw"] == pytest.approx(1, abs=1e-4)
    assert exact["gripper_majority"] < 1.0  # some transitions close the gripper
    assert tokenizer_probe.action_probe(eps, summed("action"), stride, ridge=1e-6)["r2"] < 0.8  # labels: not what was done
    rng = np.random.default_rng(1)
    noise = tokenizer_probe.action_probe(eps, lambda ep: (rng.normal(size=(len(truth(ep)[1]), 8)), truth(ep)[1]), stride)
    assert abs(noise["r2"]) < 0.1 and noise["gripper_acc"] == pytest.approx(noise["gripper_majority"], abs=0.05)
    # The penalty is chosen on held-back fitting demos: the least for features that are the
    # answer, the most for features that are noise (the mean is the best guess).
    assert tokenizer_probe.action_probe(eps, truth, stride)["ridge"] == min(tokenizer_probe.RIDGES)
    assert noise["ridge"] == max(tokenizer_probe.RIDGES)


def test_code_steadiness_and_predictability_known_answers():
    """Codes that are the sign pattern of the motion done are predicted from the motion
    (near 1) but not from the state alone, whose pose is a random walk here; codes that
    never change persist with share 1; codes drawn at random persist at about chance and
    are predicted at about the majority's rate."""
    stride, K, eps = 2, 8, _probe_episodes(n=40, T=60)
    steady, motion_codes, random_codes = [], [], []
    rng = np.random.default_rng(2)
    for ep in eps:
        ts = np.arange(0, len(ep["action"]) - stride, tokenizer_probe.PROBE_EVERY)
        moved = np.stack([ep["executed"][t:t + stride, :3].sum(0) for t in ts])
        code = torch.as_tensor((moved > 0) @ np.array([1, 2, 4]))[:, None].repeat(1, 2)  # (n, L=2), K = 8
        lat = torch.nn.functional.one_hot(code, K).float()
        motion_codes.append((ep, code, lat, ts))
        steady.append((ep, torch.zeros_like(code), torch.ones(len(ts), 2, 3), ts))
        rnd = torch.as_tensor(rng.integers(0, K, code.shape))
        random_codes.append((ep, rnd, torch.nn.functional.one_hot(rnd, K).float(), ts))
    assert tokenizer_probe.code_persistence(steady)["code_persistence"] == 1.0
    assert tokenizer_probe.code_persistence(steady)["code_cosine_next"] == pytest.approx(1.0)
    chance = tokenizer_probe.code_persistence(random_codes)
    assert chance["code_persistence"] == pytest.approx(1 / K, abs=0.04)
    assert chance["code_persistence_chance"] == pytest.approx(1 / K, abs=0.04)
    known = tokenizer_probe.code_predictability(motion_codes, stride, K, steps=400)
    assert known["code_from_motion_acc"] > 0.9
    assert known["code_from_state_acc"] < 0.4 and known["code_majority_acc"] < 0.3
    rand = tokenizer_probe.code_predictability(random_codes, stride, K, steps=400)
    assert rand["code_from_motion_acc"] < 0.25 and rand["code_from_state_acc"] < 0.25
    assert rand["code_from_state_sampled"] == pytest.approx(1 / K, abs=0.04)  # a draw from a flat guess


def test_heading_agreement_measures_what_it_says(tiny_runs, tmp_path):
    """A stand-in policy that replays the expert scores 1, its mirror image -1."""
    class Replay:
        cfg = wam.WAMConfig()

        def __init__(self, sign):
            self.sign = sign

        def predict_action_chunk(self, obs, instruction, generator=None):
            env = xarm_env.make_env(self.task)
            env.reset(seed=self.seed)
            expert, acts = experts.Expert(env), []
            for _ in range(self.cfg.horizon):
                acts.append(expert.act())
                env.step(acts[-1])
            env.close()
            return self.sign * np.stack(acts)[None]

    for sign in (1, -1):
        pol = Replay(sign)
        pol.task, pol.seed = "pick_place", 1000000
        policy, blind = heading.heading_agreement({"replay": pol}, "pick_place", [1000000])
        assert policy["replay"] == pytest.approx(sign, abs=1e-6)
        assert blind == pytest.approx(1, abs=1e-6)  # one seed: the mean heading is the expert's own
    p = run_script("experiments/heading.py", "--runs", str(tiny_runs), "--episodes", "1", "--tasks", "drawer",
                   "--json", "--out", str(tmp_path))
    res = _last_json(p)
    assert set(res) == {"fast", "joint", "lawa", "blind"} and set(res["lawa"]) == {"held_out", "training"}
    # The CLI reports what the function computes on the same seeds.
    policy, blind = heading.heading_agreement(evaluate.find_policies(str(tiny_runs), ["lawa"]), "drawer", [1000000])
    assert res["lawa"]["held_out"]["drawer"] == pytest.approx(policy["lawa"], abs=1e-6)
    assert res["blind"]["held_out"]["drawer"] == pytest.approx(blind, abs=1e-6) == pytest.approx(1, abs=1e-6)


def test_hand_off_states_are_what_they_say_and_the_script_reports_them(tiny_runs, tmp_path):
    """experiments/hand_off.py: the tower's hand-off has its first placement standing and the
    gripper released above it; insert's holds the peg 3 cm above the fixture, off the axis by
    about the asked distance (it hangs a few mm from where it was aimed), never in the hole."""
    env = xarm_env.make_env("tower")
    obs = hand_off.tower_hand_off(env, xarm_env.EVAL_SEED_OFFSET)
    assert obs is not None and env.tower_stage() == 1 and not env.holds("block_green")
    env.close()
    env = xarm_env.make_env("insert")
    hole = env.model.body_pos[env.model.body("fixture").id][:2]
    for d in hand_off.OFFSETS_MM:
        obs, aimed = hand_off.insert_hand_off(env, xarm_env.EVAL_SEED_OFFSET, d)
        peg = env.body_pose("peg")[0]
        assert obs is not None and env.holds("peg") and abs(np.linalg.norm(aimed) - d / 1000) < 1e-9
        assert abs(np.linalg.norm(peg[:2] - hole) - d / 1000) < 0.006 and peg[2] > scene.PEG_HALF + 0.02
    env.close()
    p = run_script("experiments/hand_off.py", "--runs", str(tiny_runs), "--modes", "lawa", "--episodes", "1",
                   "--out", str(tmp_path), "--json")
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert set(res["lawa"]) == {"tower", "insert_5mm", "insert_10mm", "insert_15mm"}
    assert all(c["n"] == 1 and c["heads_right_pc"] in (0, 100) and c["finished_pc"] in (0, 100)
               for c in res["lawa"].values())
    assert files.read_json(str(tmp_path / "hand_off.json")) == res


def test_learning_curve_counts_passes_and_pairs_each_point_with_the_first(tmp_path, capsys):
    """experiments/learning_curve.py: passes = steps x batch / demo frames; each point
    against the first on the same episodes (here +50 points on drawer, 0 elsewhere)."""
    def run(name, steps, drawer, info="eval_info.json", intervention=None):
        (tmp_path / name / "lawa").mkdir(parents=True)
        (tmp_path / name / "eval").mkdir()
        files.write_json(str(tmp_path / name / "lawa" / "config.json"),
                         {"train": {"steps": steps, "batch_size": 32, "data": "data", "data_fraction": 1.0},
                          "demo_frames": 3200})
        recs = [{"mode": "lawa", "task": t, "seed": s, "perturbation": "none",
                 "success": (s % 2 == 0) or (t == "drawer" and drawer)} for t in ("pick_place", "drawer") for s in range(4)]
        if intervention:  # an intervention run: its unperturbed rows count, the corrupted ones (all failures) not
            recs = [dict(r, intervention=i, success=r["success"] and i == "unperturbed")
                    for r in recs for i in ("unperturbed", intervention)]
        files.write_json(str(tmp_path / name / "eval" / info), {"per_episode": recs})
        return str(tmp_path / name)
    a, b = run("one", 100, False), run("two", 400, True)
    c = run("three", 800, True, "intervention_gaussian_info.json", "gaussian")
    png = tmp_path / "curve.png"
    assert learning_curve.main([a, b, c, "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert f"| {a} | 100 | 1.0 | 50 | 50 | 50.0 [" in out and f"| {b} | 400 | 4.0 | 50 | 100 | 75.0 [" in out
    assert f"| {c} | 800 | 8.0 | 50 | 100 | 75.0 [" in out
    assert "| +25.0 [" in out and png.exists()
    assert learning_curve.main([str(tmp_path / "missing")]) == 1


def test_missing_and_corrupt_checkpoints(tmp_path, capsys):
    """In-process (main returns the exit code; argparse exits 2): one error line each."""
    last = lambda: capsys.readouterr().err.strip().splitlines()[-1]
    assert evaluate.main(["--runs", str(tmp_path), "--out", str(tmp_path / "eval")]) == 1
    assert "no trained policy" in last()
    (tmp_path / "lawa").mkdir()
    (tmp_path / "lawa" / "ckpt.pt").write_bytes(b"garbage")
    assert evaluate.main(["--runs", str(tmp_path), "--out", str(tmp_path / "eval")]) == 1
    line = last()
    assert "corrupt" in line and "ckpt.pt" in line
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--perturb", "earthquake"])
    assert e.value.code == 2 and "unknown perturbation" in last()
    assert tokenizer_probe.main(["--runs", str(tmp_path)]) == 1
    assert "python train.py --stage tokenizer" in last()
    # The same, once, as a user runs it.
    p = run_script("evaluate.py", "--runs", str(tmp_path / "nothing"), check=False)
    assert p.returncode == 1 and "no trained policy" in p.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("args,message", [
    (["--latent-intervention", "gaussian", "--sigma=-1"], "--sigma must be >= 0"),
    (["--perturb", "light", "--severity", "2"], "--severity must be in [0, 1]"),
    (["--videos=-1"], "--videos must be >= 0"),
    (["--episodes", "0"], "--episodes must be >= 1"),
])
def test_bad_ranges_fail_with_one_line_before_any_work(args, message, capsys, tmp_path):
    """A flag out of its range stops before a policy is looked for (--runs holds none)."""
    with pytest.raises(SystemExit) as e:
        evaluate.main(args + ["--runs", str(tmp_path / "none")])
    assert e.value.code == 2 and message in capsys.readouterr().err.strip().splitlines()[-1]


def test_latency_bad_counts_fail_with_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        latency.main(["--chunks", "0"])
    assert e.value.code == 2 and "--chunks and --batch must be >= 1" in capsys.readouterr().err.strip().splitlines()[-1]


def test_figure4_shows_every_policy_the_same_expert_driven_state():
    """Figure 4's maps are drawn on one state per task, reached by the scripted expert
    (not by each policy's own rollout), so Fast-WAM's and LAWA's rows look at the same scene."""
    a, b = (figure4.expert_state("pick_place", xarm_env.TEST_SEED_OFFSET) for _ in range(2))
    assert np.array_equal(a["base"], b["base"]) and np.array_equal(a["state"], b["state"])
    env = xarm_env.make_env("pick_place")
    start, _ = env.reset(seed=xarm_env.TEST_SEED_OFFSET)
    env.close()
    assert np.linalg.norm(a["state"][:3] - start["state"][:3]) > 0.02  # the arm has moved


def test_study_plan_covers_the_papers_comparisons():
    cells, tables, evals = study.study_plan((0, 1, 2))
    assert all(len(v) == 3 for v in tables["table1"].values()) and len(tables["table1"]) == 6
    # A setting two tables share is one cell, trained once.
    assert tables["table4"][("lawa", 1.0, True)] == tables["table1"][("lawa", 1.0)][:1]
    assert tables["figure5"][("fast", 1.0, 1.0)] == tables["table1"][("fast", 1.0)][:1]
    assert tables["table7"][("lawa", 1.0)] == tables["table1"][("lawa", 1.0)][:1]
    assert tables["table6"][("none", 1.0)] == tables["table4"][("fast", 1.0, False)]
    assert cells[tables["table6"][("+LA+EP+Flow", 0.1)][0]] == dict(
        mode="lawa", seed=0, data_fraction=0.1, no_ego=False, ego_fraction=1.0, aux="flow", aux_grad=1.0)
    assert cells[tables["table6"][("+LA+EP", 1.0)][0]]["aux"] == "none"
    assert cells[tables["table7"][("fast", 0.25)][0]]["data_fraction"] == 0.25
    # 18 Table 1 cells, 6 without ego, 8 of Table 6, 4 of Table 7, 8 of Figure 5.
    assert len(cells) == 44
    # Table 2 on each mode's first full-data seed, Table 3 on every full-data LAWA seed,
    # Figure 4 on Fast-WAM's and LAWA's first.
    assert {n for n, e in evals.items() if "table2" in e} == {tables["table1"][(m, 1.0)][0] for m in wam.MODES}
    assert {n for n, e in evals.items() if "table3" in e} == set(tables["table1"][("lawa", 1.0)])
    assert {n for n, e in evals.items() if "figure4" in e} == {"fast_data1_seed0", "lawa_data1_seed0"}
    # Figure 5's orderings carry the paper's text: LAWA +3.6 (full) and +4.0 (few-shot) from 10% to
    # 100% of the clips, Fast-WAM +1.0 and +1.1.
    f5 = {claim: paper for table, claim, _, paper in study.claims(tables) if table == "Figure 5"}
    assert f5["lawa, 100% > 10% of the ego clips, full"] == pytest.approx(3.6)
    assert f5["lawa, 100% > 10% of the ego clips, few-shot"] == pytest.approx(4.0)
    assert f5["lawa gains more than fast, ego 10% -> 100%, few-shot"] == pytest.approx(2.9)
    pre = study._pretraining_jobs(cells)
    assert {"tokenizer", "tokenizer_noego_none", "tokenizer_flow_grad1", "tokenizer_grad1", "tokenizer_ego0.1",
            "video_ego0.5"} <= set(pre)


def _cell(bits):
    """A study cell's file with the given per-task successes."""
    return {"success": {t: list(v) for t, v in bits.items()}}


def test_study_claims_known_answers():
    """The paired contrast and its word on cells of known outcomes."""
    ones, zeros = _cell({"a": [1] * 10, "b": [1] * 10}), _cell({"a": [0] * 10, "b": [0] * 10})
    S = ("success",)
    loaded = {"A": ones, "B": zeros}
    c = study.paired_contrast(loaded, [(1, ["A"], S), (-1, ["B"], S)], seeds=3)
    assert c["mean"] == 100 and c["ci95"] == [100, 100] and study.word(c["ci95"]) == "reproduced"
    c = study.paired_contrast(loaded, [(1, ["B"], S), (-1, ["A"], S)], seeds=3)
    assert c["mean"] == -100 and study.word(c["ci95"]) == "not reproduced"
    c = study.paired_contrast(loaded, [(1, ["A"], S), (-1, ["A"], S)], seeds=1)
    assert c["ci95"] == [0, 0] and study.word(c["ci95"]) == "unsettled" and study.verdict(c, 5.0) == "one seed"
    # The four words: above 0; below 0; including 0 but below the paper's contrast; otherwise.
    assert [study.word(ci, 10.0) for ci in ([1, 20], [-9, -1], [-3, 8], [-3, 12])] == [
        "reproduced", "not reproduced", "smaller than the paper's", "unsettled"]
    # Three training seeds whose contrasts are +10, +20, +30: the seed-level t-interval,
    # 20 +- 4.303 * 10 / sqrt(3), includes 0.
    grid = lambda k: _cell({"a": [1] * k + [0] * (10 - k)})
    loaded = {"A0": grid(3), "A1": grid(5), "A2": grid(7), "B0": grid(2), "B1": grid(3), "B2": grid(4)}
    c = study.paired_contrast(loaded, [(1, ["A0", "A1", "A2"], S), (-1, ["B0", "B1", "B2"], S)], seeds=3)
    assert c["per_seed"] == [10, 20, 30] and c["mean"] == pytest.approx(20)
    assert c["ci95"] == pytest.approx([20 - 4.303 * 10 / 3 ** 0.5, 20 + 4.303 * 10 / 3 ** 0.5])
    assert study.word(c["ci95"]) == "unsettled" and c["interval"] == "training seeds (3)"
    # Each seed's own episode bootstrap: seed 0's contrast is +1 on one of ten episodes, so its
    # resampled means run from 0 to well above 10 points; the interval must bracket +10.
    lo, hi = c["per_seed_ci95"][0]
    assert lo == 0 and 10 < hi <= 40 and len(c["per_seed_ci95"]) == 3
    # A seed whose cells are not all done is left out; no seed at all: None.
    del loaded["B2"]
    assert study.paired_contrast(loaded, [(1, ["A0", "A1", "A2"], S), (-1, ["B0", "B1", "B2"], S)], 3)["per_seed"] == [10, 20]
    assert study.paired_contrast(loaded, [(1, ["A2"], S), (-1, ["B2"], S)], 1) is None
    # A difference of differences (Table 4's "more than"), episode by episode: (1 - 0) - (1 - 1) = 1 everywhere.
    loaded = {"L1": ones, "L0": zeros, "F1": ones, "F0": ones}
    c = study.paired_contrast(loaded, [(1, ["L1"], S), (-1, ["L0"], S), (-1, ["F1"], S), (1, ["F0"], S)], 1)
    assert c["mean"] == 100
    # Cells on other episodes are refused, not paired.
    loaded = {"A": ones, "C": _cell({"a": [1] * 9, "b": [1] * 10})}
    with pytest.raises(ValueError, match="not on the same episodes"):
        study.paired_contrast(loaded, [(1, ["A"], S), (-1, ["C"], S)], 1)
    # Cells trained from different video experts are refused, unless the claim is about the video
    # expert; a part only one of them read (LAWA's tokenizer beside Fast-WAM) is no conflict.
    part = lambda h: {"sha256": h * 64, "path": "p"}
    loaded = {"L": {**ones, "parents": {"tokenizer": part("t"), "video": part("a")}},
              "F": {**zeros, "parents": {"video": part("b")}}, "G": {**zeros, "parents": {"video": part("a")}}}
    with pytest.raises(ValueError, match=r"\['F', 'L'\] were trained from different video checkpoints"):
        study.paired_contrast(loaded, [(1, ["L"], S), (-1, ["F"], S)], 1)
    assert study.paired_contrast(loaded, [(1, ["L"], S), (-1, ["F"], S)], 1, about=("video",))["mean"] == 100
    assert study.paired_contrast(loaded, [(1, ["L"], S), (-1, ["G"], S)], 1)["mean"] == 100
    # Cells made by different code are refused, whichever seed they train; the same code passes.
    loaded = {"A0": {**ones, "code": "x"}, "A1": {**ones, "code": "x"}, "B0": {**zeros, "code": "x"},
              "B1": {**zeros, "code": "y"}}
    assert study.paired_contrast(loaded, [(1, ["A0"], S), (-1, ["B0"], S)], 1)["mean"] == 100
    with pytest.raises(ValueError, match=r"\['A0', 'A1', 'B0', 'B1'\] were made by different code"):
        study.paired_contrast(loaded, [(1, ["A0", "A1"], S), (-1, ["B0", "B1"], S)], 2)


def test_code_version_follows_code_not_comments(tmp_path):
    """study.code_version: a changed docstring or comment keeps it; a changed line of code does not."""
    for name in study.OUTCOME_FILES:
        (tmp_path / name).write_text('"""Doc."""\nX = 1  # one\n\n\ndef f():\n    """Doc."""\n    return X\n')
    base = study.code_version(str(tmp_path))
    (tmp_path / "wam.py").write_text('"""Other words."""\nX = 1  # another comment\n\n\ndef f():\n    return X\n')
    assert study.code_version(str(tmp_path)) == base
    (tmp_path / "wam.py").write_text('"""Doc."""\nX = 2\n\n\ndef f():\n    return X\n')
    assert study.code_version(str(tmp_path)) != base


def test_study_report_table3_costs(tmp_path):
    """Table 3's cost column: unperturbed - row, paired on the same episodes, from cells of known outcomes."""
    row = lambda k: {"drawer": [1] * k + [0] * (4 - k)}
    cell = {"benchmark_version": xarm_env.BENCHMARK_VERSION, "commit": "c", "success": row(3),
            "table3": {"gaussian": row(1), "shuffle": row(3), "oracle": row(4)}}
    os.makedirs(tmp_path / "cells")
    files.write_json(str(tmp_path / "cells" / "lawa_data1_seed0.json"), cell)
    files.write_json(str(tmp_path / "cells" / "lawa_data1_seed0_noego.json"),  # a one-seed table's (Table 4's) cell
                     {"benchmark_version": xarm_env.BENCHMARK_VERSION, "commit": "c", "success": row(2)})
    readme = tmp_path / "README.md"
    readme.write_text(f"# Top\n{study.README_BEGIN}\nstale\n{study.README_END}\n## Tests\n")
    study.report(str(tmp_path), "tiny", readme=str(readme))
    md = (tmp_path / "study.md").read_text()
    assert "| gaussian | 25.0 | +50.0 [" in md and "| shuffle | 75.0 | +0.0 [" in md and "| oracle | 100.0 | -25.0 [" in md
    # The README's block: only the groups that ran, the text around it kept.
    text = readme.read_text()
    assert text.startswith(f"# Top\n{study.README_BEGIN}\n") and text.endswith(f"{study.README_END}\n## Tests\n")
    assert "stale" not in text and "| gaussian | 25.0 |" not in text  # the groups' tables: study.md's
    assert f"cells, at 1 commit(s), listed in `{tmp_path.name}/study.md`." in text and "at commit(s) c." in md  # the hashes: study.md only
    assert "| lawa | 100% | 50.0 | 75.0 |" in md and "without ego |" not in text
    assert "## Pre-trained parts and code: which cells share them" in md
    assert "2 cell(s) made before cells recorded their parts and code" in md
    # Every ordering that ran is the README's, with its verdict: one seed gives none.
    assert "| Table 4 | ego helps lawa, full | +25.0 [" in text and "| episodes | +4.5 | one seed |" in text
    assert "| Table 3 | unperturbed > gaussian | +50.0 [" in text and "lawa > fast" not in text
    assert "**The answer**: of the paper's" in text and "have run, the rest not run yet: " in text
    readme.write_text("# no block\n")
    with pytest.raises(ValueError, match="needs one marked block"):
        study.report(str(tmp_path), "tiny", readme=str(readme))
    assert readme.read_text() == "# no block\n"
    assert study.main(["--budget", "tiny", "--out", str(tmp_path), "--readme", str(readme)]) == 1  # before any job
    assert study.main(["--budget", "tiny", "--out", str(tmp_path), "--readme", str(tmp_path / "none.md")]) == 1
    assert not (tmp_path / "runs").exists()


def test_study_archive_moves_a_finished_study_aside_and_the_report_names_it(tmp_path, capsys):
    """--archive: cells, checkpoints and report move into archive/NAME/ together (a policy
    left in runs/ would resume as finished); the next report starts from none and names it."""
    (tmp_path / "cells").mkdir()
    (tmp_path / "runs" / "lawa_data1_seed0").mkdir(parents=True)
    (tmp_path / "cells" / "lawa_data1_seed0.json").write_text("{}")
    (tmp_path / "timing.json").write_text("{}")
    assert study.main(["--out", str(tmp_path), "--archive", "2026-12-24_old"]) == 0
    dest = tmp_path / "archive" / "2026-12-24_old"
    assert (dest / "cells" / "lawa_data1_seed0.json").exists() and (dest / "runs" / "lawa_data1_seed0").is_dir()
    assert (dest / "timing.json").exists() and not (tmp_path / "cells").exists() and not (tmp_path / "runs").exists()
    readme = tmp_path / "README.md"
    readme.write_text(f"# Top\n{study.README_BEGIN}\nold\n{study.README_END}\n")
    res = study.report(str(tmp_path), "tiny", readme=str(readme))
    assert res["cells_done"] == []
    assert res["archived"] == [{"folder": os.path.join("archive", "2026-12-24_old"), "cells": 1}]
    assert "`archive/2026-12-24_old/` (1 cells)" in (tmp_path / "study.md").read_text()
    assert f"not mixed in: `{tmp_path.name}/archive/2026-12-24_old/`." in readme.read_text().replace("\n", " ")
    capsys.readouterr()
    for bad in ("2026-12-24_old", "../up", "new"):  # taken, a path, nothing left to archive
        assert study.main(["--out", str(tmp_path), "--archive", bad]) == 1
        assert capsys.readouterr().err.count("\n") == 1


def test_study_refuses_a_tree_with_uncommitted_changes(monkeypatch, tmp_path):
    monkeypatch.setattr(study, "_commit", lambda: "abc1234-dirty")
    with pytest.raises(ValueError, match="uncommitted changes"):
        study.study(str(tmp_path), "tiny")
    assert not (tmp_path / "cells").exists()  # refused before any work


def test_study_runs_and_resumes(tiny_data, tmp_path):
    """Two cells of the plan (LAWA and Fast-WAM, full data, seed 0) through every job kind:
    pre-training, training, Table 1's success, Table 2's perturbations, Table 3's rows,
    Figure 4, latency, and the report with its paired claims."""
    out = tmp_path / "results"
    two = ["lawa_data1_seed0", "fast_data1_seed0"]
    args = ("--data", str(tiny_data), "--out", str(out), "--cells", ",".join(two), "--allow-dirty")
    run_script("experiments/study.py", "--budget", "tiny", *args, timeout=900)
    for f in ("study.md", "study.json", "study.png", "figure4_attention.png"):
        assert (out / f).exists(), f
    assert sorted(os.listdir(out / "runs")) == ["fast_data1_seed0", "lawa_data1_seed0", "tokenizer", "video"]
    lawa, fast = (json.load(open(out / "cells" / f"{n}.json")) for n in two)
    assert lawa["split"] == "test" and lawa["seed0"] == xarm_env.TEST_SEED_OFFSET
    assert set(lawa["success"]) == {"drawer"} and lawa["success"]["drawer"] in ([0], [1])
    assert set(lawa["table3"]) == set(study.TABLE3_ROWS) and "table3" not in fast
    assert set(lawa["parents"]) == {"tokenizer", "video"} and set(fast["parents"]) == {"video"}  # hashed provenance
    assert lawa["parents"]["video"]["sha256"] == fast["parents"]["video"]["sha256"] and lawa["cpu"]
    for c in (lawa, fast):
        assert set(c["table2"]["1"]) == set(xarm_env.PERTURBATIONS) and c["figure4"].endswith(".attention.png")
    res = json.load(open(out / "study.json"))
    claims = {c["claim"]: c for c in res["claims"]}
    full = claims["lawa > fast, full"]
    a, b = lawa["success"]["drawer"][0], fast["success"]["drawer"][0]
    assert full["mean"] == 100 * (a - b) and full["interval"] == "episodes (one seed)"
    assert "mean" not in claims["lawa > fast, few-shot"]  # its cells were not run
    assert claims["unperturbed > gaussian"]["mean"] == 100 * (a - lawa["table3"]["gaussian"]["drawer"][0])
    assert res["table5"]["b1"]["lawa_gflop"] < res["table5"]["b1"]["joint_gflop"]
    md = (out / "study.md").read_text()
    for title in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "Table 6", "Table 7", "Figure 4",
                  "Figure 5", "orderings", "Wall-clock"):
        assert f"## {title}" in md or title in md, title
    timing = json.load(open(out / "timing.json"))
    assert {"train lawa_data1_seed0", "eval lawa_data1_seed0", "eval fast_data1_seed0"} <= set(timing)
    # A rerun finds every cell done: it trains and evaluates nothing.
    p = run_script("experiments/study.py", "--budget", "tiny", *args, timeout=300)
    assert "0 jobs to run" in p.stderr and "policy" not in p.stderr
    p = run_script("experiments/study.py", "--budget", "tiny", "--list", "--out", str(out))
    done = [line.split("\t")[0] for line in p.stdout.splitlines() if line.endswith("done")]
    assert sorted(done) == sorted(two)
    p = run_script("experiments/study.py", "--budget", "tiny", "--cells", "lawa_data7", "--out", str(out), check=False)
    assert p.returncode == 1 and "unknown study cell(s) lawa_data7" in p.stderr


class _ScriptedPolicy:
    """Stands in for a WAM in rollout(): the privileged expert, or 'close at once'."""

    def __init__(self, env, close_at_once=False):
        self.env, self.close_at_once, self.expert = env, close_at_once, None

    def predict_action_chunk(self, obs, instruction, **kw):
        if self.close_at_once:
            return np.array([[[0, 0, 0, 0, 1.0]]], np.float32)
        if self.expert is None:  # made after rollout's reset, from the episode's scene
            self.expert = experts.Expert(self.env)
        return self.expert.act()[None, None]


def test_grasp_diagnostics_measure_the_first_closing():
    seed = 1_000_003
    # Closing at once, without moving: the miss is the initial distance, nothing is carried.
    env = xarm_env.make_env("pick_place", masks=False)
    env.reset(seed=seed)
    d0 = 1000 * np.linalg.norm(env.tcp_pos[:2] - env.grasp_target()[:2])
    r = evaluate.rollout(_ScriptedPolicy(env, close_at_once=True), env, seed, exec_steps=1)
    assert abs(r["close_xy_mm"] - d0) < 0.2 and r["moved_mm"] < 5 and not r["success"]
    env.close()
    # The expert closes on its target and carries it.
    for task in ("pick_place", "drawer"):
        env = xarm_env.make_env(task, masks=False)
        r = evaluate.rollout(_ScriptedPolicy(env), env, seed, exec_steps=1)
        env.close()
        assert r["success"] and r["close_xy_mm"] < 6 and r["moved_mm"] >= 20, (task, r)
    rec = {"mode": "fast", "task": "drawer", "success": True, **{k: r[k] for k in ("close_xy_mm", "moved_mm")}}
    table = evaluate.table([rec], "Success")
    assert "| fast | 100.0 | 100.0 [" in table and f"| {r['close_xy_mm']:.0f} mm, 100% |" in table


def test_tower_stage_is_recorded_and_tabled():
    """The expert driven through the rollout loop builds the whole tower: stage 2; the table's
    tower line counts the episodes whose first placement ever stood."""
    env = xarm_env.make_env("tower", masks=False)
    r = evaluate.rollout(_ScriptedPolicy(env), env, 1_000_001, exec_steps=1)
    assert r["success"] and r["stage"] == 2 and r["moved_mm"] >= 20
    r0 = evaluate.rollout(_ScriptedPolicy(env, close_at_once=True), env, 1_000_001, exec_steps=1)
    env.close()
    assert not r0["success"] and r0["stage"] == 0
    recs = [{"mode": "lawa", "task": "tower", "success": False, "close_xy_mm": 5.0, "moved_mm": 30.0, "stage": s}
            for s in (1, 0, 0, 0)]
    assert "lawa 25%" in evaluate.table(recs, "Success")


def test_study_runs_cells_at_once_in_one_thread_processes(tiny_data, tiny_runs, tmp_path):
    """--jobs 2: the pre-training found, two cells trained and evaluated by children of one
    thread each, every job's time in timing.json (written from both under a lock), the
    latency table and the report after them, by the parent alone."""
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "video").symlink_to(tiny_runs / "video")  # the study's pre-training, finished
    names = ["fast_data1_seed1", f"fast_data{study.FEW_SHOT:g}_seed1"]
    assert study.main(["--budget", "tiny", "--out", str(tmp_path), "--data", str(tiny_data), "--cells",
                       ",".join(names), "--jobs", "2", "--allow-dirty", "--readme", ""]) == 0
    timing = json.load(open(tmp_path / "timing.json"))
    for n in names:
        cell = json.load(open(tmp_path / "cells" / f"{n}.json"))
        assert cell["threads"] == 1 and cell["success"]["drawer"] in ([0], [1])
        assert timing[f"train {n}"] > 0 and timing[f"eval {n}"] > 0 and (tmp_path / "logs" / f"{n}.log").exists()
    assert (tmp_path / "cells" / "table5_latency.json").exists() and (tmp_path / "study.md").exists()
    assert timing["elapsed"] > 0 and not any(k.startswith("pretrain") for k in timing)
    assert study.main(["--budget", "tiny", "--out", str(tmp_path), "--jobs", "0", "--readme", ""]) == 1


def test_step_cost_with_cached_stems_counts_no_convolution(capsys):
    """step_cost.py --cached-stems: the stems' outputs held fixed, so the forward's FLOPs drop
    by the stems' share and the step still trains the rest."""
    from experiments import step_cost
    gflop = {}
    for flags in ([], ["--cached-stems"]):
        step_cost.main(["--mode", "fast", "--batch-size", "2", "--steps", "1"] + flags)
        line = capsys.readouterr().out
        gflop[bool(flags)] = float(line.split("forward GFLOP ")[1].split()[0])
        assert ("cached" in line) == bool(flags)
    assert 0 < gflop[True] < gflop[False]
