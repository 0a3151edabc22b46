"""Batched evaluation (batched.rollouts, policy_chunks, EnvPool; evaluate.rollout is one of its slots) and the paired
statistics (paired_difference, mcnemar_exact, seed_interval, --compare): each checked
against a known answer."""
import json

import numpy as np
import pytest
import torch

import batched
import evaluate
import files
import stats
import train
import wam
import xarm_env
from conftest import run_script


def _lively(mode):
    """A default-size policy whose zero-initialised output layers are not zero, so that
    its actions depend on every input (a fresh model's are all zero)."""
    torch.manual_seed(0)
    m = wam.WorldActionModel(train.model_configs(train.TrainConfig(mode=mode), train.instruction_vocabulary())[1])
    with torch.no_grad():
        for p in m.parameters():
            if not p.abs().sum():
                p.normal_(0, 0.05)
    return m.eval()


@pytest.mark.parametrize("mode", ["lawa", "joint"])
def test_a_rows_chunk_does_not_depend_on_its_batch(mode):
    """An observation and its generator's seed give the same bits alone and at any
    position of any batch: without the ROW_BLOCK padding a batch of one, or the last
    rows of a batch of 6, sum in another order (the test fails)."""
    m = _lively(mode)
    rng = np.random.default_rng(0)
    obs = [{"base": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), "wrist": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
            "state": rng.normal(size=17).astype(np.float32), "instruction": "put the red block on the plate"}
           for _ in range(20)]
    view = evaluate.LATENT_VIEWS["shuffle"](m, 1.0) if mode == "lawa" else None
    call = lambda idx: batched.policy_chunks(m, [obs[i] for i in idx], [torch.Generator().manual_seed(100 + i)
                                                                         for i in idx], view)
    ref = {j: call([j])[0] for j in range(6)}
    assert np.abs(ref[0]).max() > 1e-3 and not np.array_equal(ref[0], ref[1])  # the chunks are not trivially equal
    for idx in ([0, 1], [2, 0, 1], [7, 8, 9, 10, 5, 4], [3, 2, 1, 0, 5], list(range(19, 5, -1)) + [1, 0]):
        chunks = call(idx)
        for p, j in enumerate(idx):
            if j in ref:
                assert np.array_equal(chunks[p], ref[j]), (idx, p)


def test_reused_env_without_masks_steps_like_a_fresh_one():
    """The pool reuses an env across episodes and renders no masks: neither may change
    what the policy sees."""
    env = xarm_env.make_env("pick_place", masks=False, perturbation="noise")
    env.reset(seed=5)
    for _ in range(3):
        env.step(np.array([0.5, -0.3, -0.2, 0.1, 1.0]))
    fresh = xarm_env.make_env("pick_place", perturbation="noise")
    pairs = [(env.reset(seed=xarm_env.EVAL_SEED_OFFSET + 3)[0], fresh.reset(seed=xarm_env.EVAL_SEED_OFFSET + 3)[0])]
    for _ in range(3):
        a = np.array([0.3, 0.4, -0.5, -0.2, 0.5])
        pairs.append((env.step(a)[0], fresh.step(a)[0]))
    for a, b in pairs:
        for k in ("base", "wrist", "state"):
            assert np.array_equal(a[k], b[k]), k
        assert a["instruction"] == b["instruction"]
    assert env.step(np.zeros(5))[4]["masks"] == {} and set(fresh.step(np.zeros(5))[4]["masks"]) == {"base", "wrist"}
    assert env.render_seconds > 0
    env.close(), fresh.close()


def test_outcomes_do_not_depend_on_num_envs_or_workers(tiny_runs):
    """Every episode's record is identical at N = 1, at N = 3 (slots refilled as episodes
    end) and with the envs stepped in two worker processes; with a latent intervention."""
    model = evaluate.find_policies(str(tiny_runs), ["lawa"])["lawa"]
    seeds = [xarm_env.EVAL_SEED_OFFSET + i for i in range(4)]
    view = evaluate.LATENT_VIEWS["gaussian"](model, 1.0)
    runs = {}
    for n, workers in ((1, 0), (3, 0), (3, 2)):
        timing = {}
        res = batched.rollouts(model, "drawer", seeds, latent_view=view, num_envs=n, workers=workers, timing=timing)
        runs[(n, workers)] = [{k: v for k, v in r.items() if k != "frames"} for r in res]
        assert timing["policy_rows"] == sum(-(-r["steps"] // batched.EXEC_STEPS) for r in res)
        assert timing["policy_calls"] < timing["policy_rows"] or n == 1
    assert runs[(1, 0)] == runs[(3, 0)] == runs[(3, 2)]
    env = xarm_env.make_env("drawer", masks=False)  # the written-out loop: one slot of the batched one
    alone = [evaluate.rollout(model, env, s, latent_view=view) for s in seeds[:2]]
    env.close()
    assert [{k: v for k, v in r.items() if k != "frames"} for r in alone] == runs[(1, 0)][:2]


def test_mcnemar_and_paired_difference_known_answers():
    # 8 pairs won by A only, 2 by B only: p = 2 * (C(10,0) + C(10,1) + C(10,2)) / 2^10.
    assert stats.mcnemar_exact(8, 2) == pytest.approx(2 * 56 / 1024)
    assert stats.mcnemar_exact(3, 3) == 1.0 and stats.mcnemar_exact(0, 0) == 1.0
    rec = lambda task, seed, s: {"task": task, "seed": seed, "success": s}
    a = [rec("t1", i, i < 8) for i in range(10)] + [rec("t2", i, True) for i in range(10)]
    b = [rec("t1", i, i < 3) for i in range(10)] + [rec("t2", i, i < 9) for i in range(10)]
    d = stats.paired_difference(a, b, n_boot=2000)
    assert d["t1"]["diff"] == pytest.approx(50) and d["t2"]["diff"] == pytest.approx(10)
    assert d["average"]["diff"] == pytest.approx(30) and d["average"]["a_only"] == 6 and d["average"]["b_only"] == 0
    assert d["average"]["mcnemar_p"] == pytest.approx(2 / 64)
    lo, hi = d["average"]["ci95"]
    assert 5 < lo < 30 < hi < 55
    same = stats.paired_difference(a, a, n_boot=100)
    assert same["average"]["diff"] == 0 and same["average"]["ci95"] == [0, 0]
    with pytest.raises(ValueError, match="same episodes"):
        stats.paired_difference(a, b[:-1])


def test_seed_interval_known_answer():
    r = stats.seed_interval([1.0, 2.0, 3.0])  # sd 1, t(2) = 4.303
    assert r["mean"] == 2 and r["ci95"] == pytest.approx([2 - 4.303 / 3 ** 0.5, 2 + 4.303 / 3 ** 0.5])
    assert stats.seed_interval([4.0])["ci95"] is None
    assert stats.verdict([0.5, 3], "lawa", "fast") == "lawa > fast"
    assert stats.verdict([-1, 3]).startswith("unsettled")


def test_compare_command(tmp_path):
    def info(path, wins):
        recs = [{"mode": m, "task": "drawer", "seed": 1_000_000 + i, "success": bool(w), "perturbation": "none"}
                for m, ws in wins.items() for i, w in enumerate(ws)]
        path.write_text(json.dumps({"per_episode": recs, "split": "val", "benchmark_version": 3, "exec_steps": 2}))
        return str(path)
    f0 = info(tmp_path / "s0.json", {"lawa": [1, 1, 1, 0], "fast": [1, 0, 0, 0]})
    f1 = info(tmp_path / "s1.json", {"lawa": [1, 1, 0, 0], "fast": [0, 0, 0, 0]})
    p = run_script("evaluate.py", "--compare", f"{f0},{f1}@mode=lawa", f"{f0},{f1}@mode=fast", "--json",
                   "--out", str(tmp_path / "cmp"), "--bootstrap", "500")
    res = json.loads(p.stdout.strip().splitlines()[-1])["over_seeds"]["average"]
    assert res["per_seed"] == [50.0, 50.0] and res["mean"] == 50 and res["ci95"] == [50, 50]
    assert "mode=lawa > mode=fast" in p.stdout
    # Different episodes on the two sides: one clear error line, exit code 1.
    f2 = info(tmp_path / "s2.json", {"fast": [1, 0, 0]})
    p = run_script("evaluate.py", "--compare", f"{f0}@mode=lawa", f"{f2}@mode=fast", check=False)
    assert p.returncode == 1 and "not on the same episodes" in p.stderr
    p = run_script("evaluate.py", "--compare", f"{f0}", f"{f0}@mode=fast", check=False)
    assert p.returncode == 1 and "episode twice" in p.stderr


def test_eval_info_names_its_provenance(tiny_runs, tmp_path):
    p = run_script("evaluate.py", "--runs", str(tiny_runs), "--modes", "fast", "--tasks", "drawer", "--episodes", "2",
                   "--split", "test", "--num-envs", "2", "--videos", "0", "--out", str(tmp_path))
    info = json.load(open(tmp_path / "eval_info.json"))
    assert [r["seed"] for r in info["per_episode"]] == [xarm_env.TEST_SEED_OFFSET, xarm_env.TEST_SEED_OFFSET + 1]
    assert info["split"] == "test" and info["benchmark_version"] == xarm_env.BENCHMARK_VERSION and info["num_envs"] == 2
    ck = info["checkpoints"]["fast"]
    assert ck["path"].endswith("fast/ckpt.pt") and ck["sha256"] == files.file_hash(ck["path"]) and len(ck["sha256"]) == 16
    assert info["wall_s"] >= info["timing"]["policy_s"] + info["timing"]["env_s"] - 0.5
    assert info["timing"]["render_s"] <= info["timing"]["env_s"]
    p = run_script("evaluate.py", "--runs", str(tiny_runs), "--seed", "2999999", "--episodes", "2", check=False)
    assert p.returncode == 2 and "leaves the val range" in p.stderr
