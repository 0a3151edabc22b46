"""The study: every table and figure of the paper's experiments at CPU scale, numbered as
the paper numbers them, at the README's defaults, on the test seeds (Experiments).

  python experiments/study.py                  # the whole plan (19 h on 2 cores at the last defaults), resumable
  python experiments/study.py --list           # its cells, and what each one feeds
  python experiments/study.py --cells lawa_data1_seed0,fast_data1_seed0    # a part of it
  python experiments/study.py --report         # the tables from the cells finished so far
  python experiments/study.py --archive 2026-12-24_previous-defaults   # move a finished study aside
  python experiments/study.py --budget tiny    # the whole pipeline in a minute (the tests)
  python experiments/study.py --budget full --jobs 2    # at --preset full, two cells at once (one thread each)

Table 1: every mode, few-shot (10% of the demos) and full, three training seeds. Table 2:
seven perturbations at severity 1 and 0.5. Table 3: Gaussian, shuffle and the oracle on
every full-data LAWA seed. Table 4: without the egocentric clips. Table 5: latency and
GFLOP per chunk. Table 6: the components. Table 7: 25 / 50 / 100% of the demos. Figure 4:
attention on the same expert-driven states. Figure 5: 10 / 50 / 100% of the clips.

A cell is one policy, trained by train.run at the defaults with the cell's flags and
evaluated on the test seeds by every table that reads it, in one job; it leaves a small
JSON file of per-episode outcomes (<out>/cells/<name>.json) and needs neither its
checkpoint nor a rerun, so the study runs in parts, across sessions, and the report reads
whatever cells exist. Each ordering the paper claims is a paired difference on the same
test episodes with one word of VERDICTS.
"""
import argparse
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository root
sys.path.insert(0, ROOT)
import batched  # noqa: E402  (after the path: run as python experiments/study.py)
import evaluate  # noqa: E402
import files  # noqa: E402
import stats  # noqa: E402
import train  # noqa: E402
import wam  # noqa: E402
import xarm_env  # noqa: E402
from experiments import figure4, latency  # noqa: E402
from experiments.paper import FEW_SHOT, PAPER  # noqa: E402

# The study's budgets. "default" is the README's: train.py's default steps (the preset's),
# 50 test episodes per task, Table 2 at 20; "full" the same at train.py's --preset full (the
# passes the learning curve asks for); "tiny" is for the tests.
_DEFAULT_BUDGET = dict(preset="default", seeds=(0, 1, 2), ablation_seeds=(0,), tasks=xarm_env.TASKS, split="test",
                       episodes=50, perturb_episodes=20, severities=(1.0, 0.5), latency_chunks=30,
                       latency_batches=(1, batched.NUM_ENVS), num_envs=batched.NUM_ENVS, workers=batched.WORKERS)
STUDY_BUDGETS = {
    "default": _DEFAULT_BUDGET,
    "full": dict(_DEFAULT_BUDGET, preset="full"),
    # Envs stepped in-process (workers 0): a worker's start costs more than a 1-episode cell.
    "tiny": dict(preset="tiny", seeds=(0, 1), ablation_seeds=(0,), tasks=("drawer",), split="test", episodes=1,
                 perturb_episodes=1, severities=(1.0,), latency_chunks=3, latency_batches=(1,),
                 num_envs=batched.NUM_ENVS, workers=0),
}
DATA_SCALE = (0.25, 0.5, 1.0)   # Table 7's shares of the demos
EGO_SCALE = (0.1, 0.5, 1.0)     # Figure 5's shares of the egocentric clips
TABLE3_ROWS = ("gaussian", "shuffle", "oracle")
# Table 6's rows: (row, mode, cell settings). The auxiliary losses shape the latent, as in
# the paper (aux_grad = 1); "none" is Fast-WAM without egocentric pre-training.
TABLE6_ROWS = (("none", "fast", dict(no_ego=True)), ("+LA", "lawa", dict(no_ego=True, aux="none")),
               ("+LA+EP", "lawa", dict(aux="none")), ("+LA+EP+Flow", "lawa", dict(aux="flow", aux_grad=1.0)),
               ("+LA+EP+Mask", "lawa", dict(aux="mask", aux_grad=1.0)))



def cell_name(mode, seed=0, data_fraction=1.0, no_ego=False, ego_fraction=1.0, aux="mask", aux_grad=0.0):
    return (f"{mode}_data{data_fraction:g}_seed{seed}" + ("_noego" if no_ego else "")
            + (f"_ego{ego_fraction:g}" if ego_fraction < 1 else "") + ("" if aux == "mask" else f"_aux{aux}")
            + (f"_grad{aux_grad:g}" if aux_grad else ""))


def study_plan(seeds, ablation_seeds=(0,)):
    """Every policy the study trains (by name: a setting shared by two tables is trained
    once), the table groups that read them ({table: {key: [cell per training seed]}}), and
    what each cell is evaluated on beyond Table 1's success ({cell: ["table2", ...]})."""
    cells = {}

    def cell(mode, seed, data_fraction, **kw):
        c = dict(mode=mode, seed=seed, data_fraction=data_fraction, no_ego=False, ego_fraction=1.0, aux="mask",
                 aux_grad=0.0)
        c.update(kw)
        cells[cell_name(**c)] = c
        return cell_name(**c)

    settings = (FEW_SHOT, 1.0)
    tables = {
        "table1": {(m, f): [cell(m, s, f) for s in seeds] for f in settings for m in wam.MODES},
        "table4": {(m, f, ego): [cell(m, s, f, no_ego=not ego) for s in ablation_seeds]
                   for f in settings for m in wam.MODES for ego in (False, True)},
        "table6": {(row, f): [cell(m, s, f, **kw) for s in ablation_seeds]
                   for f in settings for row, m, kw in TABLE6_ROWS},
        "table7": {(m, f): [cell(m, s, f) for s in ablation_seeds] for m in ("fast", "lawa") for f in DATA_SCALE},
        "figure5": {(m, f, e): [cell(m, s, f, ego_fraction=e) for s in ablation_seeds]
                    for m in ("fast", "lawa") for f in settings for e in EGO_SCALE},
    }
    evals = {name: [] for name in cells}
    for m in wam.MODES:
        evals[tables["table1"][(m, 1.0)][0]].append("table2")
    for name in tables["table1"][("lawa", 1.0)]:
        evals[name].append("table3")
    for m in ("fast", "lawa"):
        evals[tables["table1"][(m, 1.0)][0]].append("figure4")
    return cells, tables, evals


def _pretraining_jobs(cells):
    """The tokenizers and video experts the cells need, each trained once (by name)."""
    jobs = {}
    for c in cells.values():
        ego = dict(no_ego=c["no_ego"], ego_fraction=c["ego_fraction"])
        jobs[train.video_name(train.TrainConfig(stage="video", **ego))] = dict(stage="video", **ego)
        if c["mode"] == "lawa":
            aux = dict(aux=c["aux"], aux_grad=c["aux_grad"])
            jobs[train.tokenizer_name(train.make_config(stage="tokenizer", **aux, **ego))] = dict(
                stage="tokenizer", **aux, **ego)
    return jobs


# Rough seconds per job on the AVX-512 EPYC (v4 defaults), for the ETA only.
TRAIN_S = {"tokenizer": 270, "video": 175, "fast": 1100, "joint": 1150, "lawa": 1370}
EPISODE_S, ORACLE_EPISODE_S = 1.5, 4.0


def study(out, budget_name="default", data="data", only=None, readme=None, allow_dirty=False, jobs=1,
          worker=False):
    """Train and evaluate every cell (or those named in `only`) and the latency table,
    then write the report. Finished jobs are skipped, so a rerun resumes. Cells come
    from a committed tree only (unless allow_dirty), so that each names its code.
    jobs > 1: the pre-training first, then that many cells at once, each in a child
    process of one thread (_parallel); the latency table last, alone. worker: one such
    child (its cells' jobs only: no latency, no report)."""
    b = STUDY_BUDGETS[budget_name]
    cells, tables, evals = study_plan(b["seeds"], b["ablation_seeds"])
    if only:
        unknown = sorted(set(only) - set(cells))
        if unknown:
            raise ValueError(f"unknown study cell(s) {', '.join(unknown)}; `--list` names the plan's")
        cells = {n: c for n, c in cells.items() if n in only}
    if _commit().endswith("-dirty") and not allow_dirty:
        raise ValueError("the working tree has uncommitted changes outside results/ (git status): commit them, "
                         "so that every cell names the code it came from, or pass --allow-dirty")
    runs, cell_dir = os.path.join(out, "runs"), os.path.join(out, "cells")
    os.makedirs(cell_dir, exist_ok=True)
    common = {"preset": b["preset"], "runs": runs, "data": data}
    n_task = len(b["tasks"])
    todo = {n: c for n, c in cells.items() if not os.path.exists(os.path.join(cell_dir, n + ".json"))}
    pre, cell_jobs = [], []  # (name, estimated seconds, function)
    scale = lambda stage: train.DEFAULT_STEPS[b["preset"]][stage] / train.DEFAULT_STEPS["default"][stage]
    for name, j in _pretraining_jobs(todo).items():
        pre.append((f"pretrain {name}", TRAIN_S[j["stage"]] * scale(j["stage"]),
                    lambda j=j: _train({**common, **j})))
    for name, c in todo.items():
        path, run = os.path.join(cell_dir, name + ".json"), os.path.join(runs, name)
        est = n_task * b["episodes"] * EPISODE_S
        est += n_task * b["episodes"] * (2 * EPISODE_S + ORACLE_EPISODE_S) * ("table3" in evals[name])
        est += n_task * b["perturb_episodes"] * len(xarm_env.PERTURBATIONS) * len(b["severities"]) * EPISODE_S * (
            "table2" in evals[name])
        cell_jobs.append((f"train {name}", TRAIN_S[c["mode"]] * scale("policy"),
                          lambda c=c, run=run: _train({**common, **c, "stage": "policy", "out": run})))
        cell_jobs.append((f"eval {name}", est, lambda name=name, c=c, run=run, path=path: _evaluate_cell(
            name, c, evals[name], b, run, path)))
    latency_path = os.path.join(cell_dir, "table5_latency.json")
    last = [] if worker or os.path.exists(latency_path) else [
        ("eval latency", 60, lambda: files.write_json(latency_path, _latency(b)))]
    timing_path = os.path.join(out, "timing.json")
    at_once = min(jobs, max(1, len(todo)))
    est = sum(e for _, e, _ in pre + last) + sum(e for _, e, _ in cell_jobs) / at_once
    print(f"study ({budget_name}): {len(cells)} cells, {len(pre + cell_jobs + last)} jobs to run, estimated "
          f"{est / 3600:.1f} h on 2 cores{f', {at_once} cells at once' if at_once > 1 else ''}; results in {out}/",
          file=sys.stderr)
    t0 = time.time()
    if at_once > 1 and not worker:
        rc = (_run_jobs(pre, timing_path) or _parallel(list(todo), at_once, out, budget_name, data, allow_dirty)
              or _run_jobs(last, timing_path))
    else:
        rc = _run_jobs(pre + cell_jobs + last, timing_path)
    if not worker:  # the command's own wall-clock: with cells at once, less than its jobs' sum
        _add_timing(timing_path, {"elapsed": time.time() - t0})
    if rc or worker:
        return rc
    report(out, budget_name, readme)
    return 0


def _add_timing(path, seconds):
    """Add {job: seconds} to timing.json, summed over every run of the command (a resumed job
    adds its new time), so the study's cost is known however often it was interrupted. Under
    a lock: cells run at once write it from several processes."""
    import fcntl
    folder = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)  # the lock: on the folder, no file left
    try:
        fcntl.flock(folder, fcntl.LOCK_EX)
        timing = files.read_json(path) if os.path.exists(path) else {}
        for k, v in seconds.items():
            timing[k] = round(timing.get(k, 0.0) + v, 1)
        files.write_json(path, timing)
    finally:
        os.close(folder)  # closing releases the lock


def _run_jobs(jobs, timing_path):
    """Run (name, estimated seconds, function) jobs in order: 0, or 130 once one is interrupted."""
    remaining, ran_est, ran_s, t0 = sum(e for _, e, _ in jobs), 0.0, 0.0, time.time()
    for i, (name, est, fn) in enumerate(jobs):
        t = time.time()
        try:
            result = fn()
        except KeyboardInterrupt:  # during an evaluation: that cell's file is not written
            result = "interrupted"
        interrupted, dt, remaining = result == "interrupted", time.time() - t, remaining - est
        if result != "found":  # a job found finished took no time and says nothing about speed
            _add_timing(timing_path, {name: dt})
            ran_est, ran_s = ran_est + est, ran_s + dt
        if interrupted:
            print(f"study interrupted at {name}; rerun the same command to resume", file=sys.stderr)
            return 130
        eta = remaining * (ran_s / ran_est if ran_est else 1.0)
        print(f"[study {i + 1}/{len(jobs)}] {name}: {dt:.0f} s; elapsed {(time.time() - t0) / 60:.1f} min, "
              f"ETA {eta / 60:.1f} min", file=sys.stderr)
    return 0


def _parallel(names, n, out, budget_name, data, allow_dirty):
    """The cells `names`, n at a time, each trained and evaluated by a child `study.py --worker
    --cells NAME` of one thread (OMP_NUM_THREADS=1), its output in <out>/logs/NAME.log: the
    joint layers' small matrix products use a second thread poorly, so two one-thread jobs
    do more steps per second between them than one job of two threads. 0 when every cell
    finished, 130 if interrupted, 1 if a cell failed (the others run on)."""
    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    waiting, running, failed, t0 = list(names), {}, [], time.time()
    old_term = signal.signal(signal.SIGTERM, signal.default_int_handler)  # a stop by SIGTERM stops the children too
    try:
        while waiting or running:
            while waiting and len(running) < n:
                name = waiting.pop(0)
                cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--budget", budget_name, "--out", out,
                       "--data", data, "--cells", name, "--readme", ""] + (["--allow-dirty"] if allow_dirty else [])
                log = open(os.path.join(out, "logs", name + ".log"), "w")
                running[name] = (subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log)
                print(f"[study] started {name} (log: {log.name})", file=sys.stderr)
            time.sleep(1)
            for name, (proc, log) in list(running.items()):
                if proc.poll() is None:
                    continue
                log.close()
                del running[name]
                failed += [name] if proc.returncode else []
                print(f"[study] {name} {'failed (see its log)' if proc.returncode else 'done'}; elapsed "
                      f"{(time.time() - t0) / 60:.1f} min, {len(waiting) + len(running)} cell(s) left", file=sys.stderr)
    except KeyboardInterrupt:  # a child checkpoints on the signal (a stopped evaluation writes no cell)
        for proc, log in running.values():
            proc.terminate()
            proc.wait()
            log.close()
        print("study interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old_term)
    if failed:
        print(f"error: cell(s) {', '.join(failed)} failed: see {os.path.join(out, 'logs')}/", file=sys.stderr)
        return 1
    return 0


def _train(fields):
    """One training stage from TrainConfig fields (steps 0: the stage's default); "found" where
    its run had already finished, "interrupted" on SIGINT/SIGTERM (the stage has checkpointed:
    a rerun resumes it)."""
    cfg = train.make_config(**fields)
    if train.finished(os.path.join(train.run_dir(cfg), "ckpt.pt")):
        return "found"
    try:
        train.run(cfg)
    except train.Interrupted as e:
        return "interrupted" if e.by_signal else None


def outcomes(records, seed0, episodes):
    """Per-episode successes as {task: [0/1 for seeds seed0, seed0 + 1, ...]}."""
    by = {(r["task"], r["seed"]): int(r["success"]) for r in records}
    tasks = list(dict.fromkeys(r["task"] for r in records))
    return {t: [by[(t, seed0 + i)] for i in range(episodes)] for t in tasks}


def _commit():
    """HEAD's short hash, "-dirty" if a tracked file outside results/ differs from it (the
    study itself rewrites results/timing.json and the cells while it runs)."""
    git = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, check=True, cwd=ROOT).stdout.strip()
    try:
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results")
        return git("rev-parse", "--short", "HEAD") + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# The files whose code decides a cell's outcome: the benchmark, the demos, the models,
# their training and the rollouts. Not the study's own report, statistics or plots.
OUTCOME_FILES = ("xarm_env.py", "scene.py", "experts.py", "egocentric.py", "data.py", "encoders.py", "tokenizer.py",
                 "wam.py", "trainer.py", "train.py", "batched.py", "evaluate.py", "files.py")


def code_version(root=ROOT):
    """sha256 (12 hex) of OUTCOME_FILES' syntax trees with docstrings dropped: a change
    of code changes it, a reworded comment or docstring does not, so cells run across
    sessions compare only where the code that made them is the same."""
    import ast
    import hashlib
    h = hashlib.sha256()
    for name in OUTCOME_FILES:
        with open(os.path.join(root, name)) as f:
            tree = ast.parse(f.read())
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                    and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
        h.update(name.encode() + ast.dump(tree).encode())
    return h.hexdigest()[:12]


def _cpu():
    """The machine's CPU model (a cell's timings and its float bits belong to it)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((l.split(":", 1)[1].strip() for l in f if l.startswith("model name")), "unknown")
    except OSError:
        return "unknown"


def _evaluate_cell(name, c, cell_evals, b, run, path):
    """Every table's rollouts of one trained cell, on the same test seeds, into one file."""
    model = evaluate.policy_from(os.path.join(run, "ckpt.pt"))
    seed0, tasks, mode = xarm_env.SPLIT_SEEDS[b["split"]], b["tasks"], c["mode"]
    ev = dict(num_envs=b["num_envs"], workers=b["workers"])
    res = {"cell": c, "split": b["split"], "seed0": seed0, "benchmark_version": xarm_env.BENCHMARK_VERSION,
           "commit": _commit(), "code": code_version(), "checkpoint_sha256": model.source["sha256"],
           "parents": model.source["parents"], "cpu": _cpu(), "threads": torch.get_num_threads(),
           "episodes": b["episodes"]}
    recs = evaluate.evaluate_success({mode: model}, tasks, b["episodes"], seed0, desc=name, **ev)
    res["success"] = outcomes(recs, seed0, b["episodes"])
    if "table3" in cell_evals:
        recs, _ = evaluate.intervention_rows(model, tasks, b["episodes"], seed0, TABLE3_ROWS, **ev)
        res["table3"] = {row: outcomes([r for r in recs if r["intervention"] == row], seed0, b["episodes"])
                         for row in TABLE3_ROWS}
    if "table2" in cell_evals:
        res["table2"], res["perturb_episodes"] = {}, b["perturb_episodes"]
        for sev in b["severities"]:
            recs, _ = evaluate.perturbation_rows({mode: model}, tasks, b["perturb_episodes"], seed0,
                                                 xarm_env.PERTURBATIONS, sev, **ev)
            res["table2"][f"{sev:g}"] = {x: outcomes([r for r in recs if r["perturbation"] == x], seed0,
                                                     b["perturb_episodes"]) for x in xarm_env.PERTURBATIONS}
    if "figure4" in cell_evals:  # this cell's row of the figure, stacked with the other mode's in the report
        res["figure4"] = name + ".attention.png"
        files.save_image(os.path.join(os.path.dirname(path), res["figure4"]),
                         figure4.attention_row(model, tasks, seed0))
    files.write_json(path, res)


def _latency(b):
    """Table 5 at random init (latency does not depend on the weights), at batch 1 and the
    evaluation's batch."""
    models = latency.latency_models(None)[0]
    return {f"b{n}": latency.latency(models, b["latency_chunks"], n) for n in b["latency_batches"]}


# ----------------------------------------------------------------------------
# The report: tables, paired claims, plots
# ----------------------------------------------------------------------------
def episodes(cell, path):
    """One cell's outcomes along `path` (("success",), ("table3", "gaussian"), ("table2",
    "1", "camera"), or ("table2", "1") for all perturbations pooled) as {(.., task, i): 0/1}."""
    node = cell
    for p in path:
        node = node[p]
    out = {}

    def walk(node, prefix):
        if isinstance(node, list):
            out.update({prefix + (i,): v for i, v in enumerate(node)})
        else:
            for k, v in node.items():
                walk(v, prefix + (k,))
    walk(node, ())
    return out


def _refuse_mixed(values, what, fix):
    """Raise where the named cells' values (name -> hash) are not all one."""
    if len(set(values.values())) > 1:
        raise ValueError(f"the cells {sorted(values)} were {what} "
                         f"({', '.join(f'{n}: {v[:12]}' for n, v in sorted(values.items()))}): {fix}")


def same_parents(cells, names, about=()):
    """Refuse a comparison whose cells were trained from different pre-trained parts
    (tokenizer, video or latent checkpoints, by hash), unless the claim is about that
    part (`about`: Table 4 compares video and tokenizer pre-trained with and without
    the egocentric clips). A cell without the record (made before cells kept it) passes."""
    for kind in ("tokenizer", "video", "latent"):
        if kind not in about:
            _refuse_mixed({n: c["parents"][kind]["sha256"] for n, c in zip(names, cells)
                           if kind in (c.get("parents") or {})}, f"trained from different {kind} checkpoints",
                          f"retrain them from one, or compare them only in a claim about the {kind}")


def same_code(cells, names):
    """Refuse a comparison whose cells were made by different code (code_version; a
    cell made before cells kept it passes)."""
    _refuse_mixed({n: c["code"] for n, c in zip(names, cells) if c.get("code")}, "made by different code",
                  "rerun the older ones")


def paired_contrast(loaded, terms, seeds, about=()):
    """A claim's contrast sum_k w_k * success_k (points), each term (w, group, path) a cell
    group (one cell per training seed) read along `path`, paired on the same episodes and
    trained from the same pre-trained parts (but those the claim is `about`) by the same code.
    Over two or more seeds: the seed-level t-interval of the per-seed values; for one, a
    paired bootstrap over its episodes. Each seed's own episode bootstrap rides along
    ("per_seed_ci95"), so a reader sees where one seed disagrees with the others.
    None until every term's cell of some seed exists."""
    per_seed, per_seed_ci, used = [], [], []
    for s in range(seeds):
        cols = []
        for w, group, path in terms:
            cell = loaded.get(group[s]) if s < len(group) else None
            if cell is None:
                break
            try:
                cols.append((w, episodes(cell, path)))
            except KeyError:  # the cell was not evaluated on this table
                break
        if len(cols) < len(terms):
            continue
        same_parents([loaded[g[s]] for _, g, _ in terms], [g[s] for _, g, _ in terms], about)
        used += [g[s] for _, g, _ in terms]
        keys = list(cols[0][1])
        if any(set(c) != set(keys) for _, c in cols):
            raise ValueError(f"a claim's cells are not on the same episodes: {[g[s] for _, g, _ in terms]}")
        d = 100.0 * np.array([sum(w * c[k] for w, c in cols) for k in keys], float)
        per_seed.append(float(d.mean()))
        boot = stats.bootstrap_mean(d, [k[-2] for k in keys])  # resampled within each task
        per_seed_ci.append([float(x) for x in np.percentile(boot, [2.5, 97.5])])
    if not per_seed:
        return None
    same_code([loaded[n] for n in used], used)  # every seed's cells, not only one seed's
    if len(per_seed) == 1:
        return {"mean": per_seed[0], "ci95": per_seed_ci[0], "per_seed": per_seed, "per_seed_ci95": per_seed_ci,
                "interval": "episodes (one seed)"}
    return {**stats.seed_interval(per_seed), "per_seed_ci95": per_seed_ci,
            "interval": f"training seeds ({len(per_seed)})"}


VERDICTS = ("reproduced", "smaller than the paper's", "not reproduced", "unsettled", "one seed")


def word(ci, paper=None, one_seed=False):
    """The verdict on the paper's ordering (contrast > 0), from its 95% interval: reproduced
    (above 0), not reproduced (below 0), smaller than the paper's (it includes 0 and excludes
    the paper's contrast), unsettled otherwise. Every claim here compares retrained models,
    so one training seed's interval over episodes gives none: "one seed"."""
    if one_seed:
        return "one seed"
    if ci[0] > 0:
        return "reproduced"
    if ci[1] < 0:
        return "not reproduced"
    return "smaller than the paper's" if paper is not None and ci[1] < paper else "unsettled"


def verdict(c, paper):
    """word() for a contrast of paired_contrast."""
    return word(c["ci95"], paper, one_seed=len(c["per_seed"]) == 1)


# The pre-trained parts a table's claims compare (and so may differ between its cells):
# Table 4 and Figure 5 pre-train with and without (part of) the egocentric clips, Table 6
# the tokenizer with and without them and its auxiliary loss.
ABOUT = {"Table 4": ("tokenizer", "video"), "Table 6": ("tokenizer", "video"), "Figure 5": ("tokenizer", "video")}


def claims(tables):
    """Every ordering the paper claims, as (table, claim, terms, the paper's contrast)."""
    t1, t4, t6, t7, f5 = (tables[k] for k in ("table1", "table4", "table6", "table7", "figure5"))
    S, out = ("success",), []
    for f, label in ((FEW_SHOT, "few-shot"), (1.0, "full")):
        for a, b in (("lawa", "fast"), ("lawa", "joint"), ("joint", "fast")):
            out.append(("Table 1", f"{a} > {b}, {label}", [(1, t1[(a, f)], S), (-1, t1[(b, f)], S)],
                        PAPER["table1"][(a, f)] - PAPER["table1"][(b, f)]))
    for a, b in (("lawa", "fast"), ("lawa", "joint")):
        out.append(("Table 2", f"{a} > {b}, all perturbations, severity 1",
                    [(1, t1[(a, 1.0)][:1], ("table2", "1")), (-1, t1[(b, 1.0)][:1], ("table2", "1"))],
                    PAPER["table2"][a]["total"] - PAPER["table2"][b]["total"]))
    for row in ("gaussian", "shuffle"):
        out.append(("Table 3", f"unperturbed > {row}", [(1, t1[("lawa", 1.0)], S),
                                                        (-1, t1[("lawa", 1.0)], ("table3", row))],
                    PAPER["table3"]["unperturbed"] - PAPER["table3"][row]))
    for f, label in ((FEW_SHOT, "few-shot"), (1.0, "full")):
        for m in wam.MODES:
            out.append(("Table 4", f"ego helps {m}, {label}", [(1, t4[(m, f, True)], S), (-1, t4[(m, f, False)], S)],
                        PAPER["table1"][(m, f)] - PAPER["table4_noego"][(m, f)]))
        gain = lambda m: PAPER["table1"][(m, f)] - PAPER["table4_noego"][(m, f)]
        out.append(("Table 4", f"ego helps lawa more than fast, {label}",
                    [(1, t4[("lawa", f, True)], S), (-1, t4[("lawa", f, False)], S),
                     (-1, t4[("fast", f, True)], S), (1, t4[("fast", f, False)], S)], gain("lawa") - gain("fast")))
        col = 0 if f == FEW_SHOT else 1
        for a, b in (("+LA", "none"), ("+LA+EP", "+LA"), ("+LA+EP+Mask", "+LA+EP"), ("+LA+EP+Mask", "+LA+EP+Flow")):
            out.append(("Table 6", f"{a} > {b}, {label}", [(1, t6[(a, f)], S), (-1, t6[(b, f)], S)],
                        PAPER["table6"][a][col] - PAPER["table6"][b][col]))
        scale_gain = lambda m: PAPER["table1"][(m, f)] - PAPER["figure5"][(m, f)]
        out.append(("Figure 5", f"lawa, 100% > 10% of the ego clips, {label}",
                    [(1, f5[("lawa", f, 1.0)], S), (-1, f5[("lawa", f, 0.1)], S)], scale_gain("lawa")))
        out.append(("Figure 5", f"lawa gains more than fast, ego 10% -> 100%, {label}",
                    [(1, f5[("lawa", f, 1.0)], S), (-1, f5[("lawa", f, 0.1)], S),
                     (-1, f5[("fast", f, 1.0)], S), (1, f5[("fast", f, 0.1)], S)],
                    scale_gain("lawa") - scale_gain("fast")))
    for f in DATA_SCALE:
        out.append(("Table 7", f"lawa > fast, {100 * f:g}% of the demos",
                    [(1, t7[("lawa", f)], S), (-1, t7[("fast", f)], S)],
                    PAPER["table7"][("lawa", f)] - PAPER["table7"][("fast", f)]))
    return out


def _fmt(v):
    """A group's success: the mean [seed-level interval] (per-seed values), or one seed's value."""
    if v is None:
        return "—"
    if len(v["per_seed"]) == 1:
        return f"{v['mean']:.1f}"
    return (f"{v['mean']:.1f} [{v['ci95'][0]:.1f}, {v['ci95'][1]:.1f}] ("
            + " / ".join(f"{x:.1f}" for x in v["per_seed"]) + ")")


def _contrast(c):
    """A paired contrast as "+mean [+low, +high]" (points)."""
    return f"{c['mean']:+.1f} [{c['ci95'][0]:+.1f}, {c['ci95'][1]:+.1f}]"


def report(out, budget_name="default", readme=None):
    """study.md, study.json and study.png from the cells in <out>/cells (any subset of the plan);
    with `readme`, the summary of what has run also replaces that file's study block."""
    b = STUDY_BUDGETS[budget_name]
    cells, tables, _ = study_plan(b["seeds"], b["ablation_seeds"])
    cell_dir = os.path.join(out, "cells")
    os.makedirs(out, exist_ok=True)
    loaded = {n: files.read_json(os.path.join(cell_dir, n + ".json")) for n in cells
              if os.path.exists(os.path.join(cell_dir, n + ".json"))}
    versions = {c["benchmark_version"] for c in loaded.values()}
    if len(versions) > 1:
        raise ValueError(f"the cells in {cell_dir} come from benchmark versions {sorted(versions)}; "
                         f"delete the old ones")
    tasks = list(b["tasks"])

    def rate(name, path=("success",), task=None):
        e = episodes(loaded[name], path)
        vals = [v for k, v in e.items() if task is None or k[-2] == task]
        return 100.0 * float(np.mean(vals))

    def group(names, path=("success",), task=None):
        """The cells' success over training seeds (mean, t-interval, per-seed), None if none has it."""
        vals = []
        for n in (n for n in names if n in loaded):
            try:
                vals.append(rate(n, path, task))
            except KeyError:  # the cell was not evaluated on this table
                pass
        return stats.seed_interval(vals) if vals else None

    title = f"The study (benchmark v{next(iter(versions), xarm_env.BENCHMARK_VERSION)}, {b['split']} seeds)"
    commits = sorted({c["commit"] for c in loaded.values()})

    def made(at):
        return (f"Made by `python experiments/study.py{'' if budget_name == 'default' else ' --budget ' + budget_name}` "
                f"from {len(loaded)} of the plan's {len(cells)} cells, at {at}. Budget: train.py's defaults "
                f"(`--preset {b['preset']}`), {b['episodes']} {b['split']} episodes per task from seed "
                f"{xarm_env.SPLIT_SEEDS[b['split']]:,}. Success in %; a group of training seeds is shown as its mean "
                f"[95% t-interval over seeds] (per-seed values)")
    md = [f"# {title}\n", made("commit(s) " + (", ".join(commits) or "—")) + "; '—': not run yet.\n"]
    res = {"budget": b, "cells_done": sorted(loaded), "groups": {}, "claims": [],
           "archived": [{"folder": os.path.relpath(f, out), "cells": n} for f, n in archived(out)]}
    if res["archived"]:
        md.append("Earlier studies, at other defaults and never mixed with this one: " + ", ".join(
            f"`{a['folder']}/` ({a['cells']} cells)" for a in res["archived"]) + ".\n")

    contrasts = {}

    def contrast(terms, about=()):
        """paired_contrast once per set of terms: Table 3's costs are also two of the claims."""
        key = repr(terms)
        if key not in contrasts:
            contrasts[key] = paired_contrast(loaded, terms, len(b["seeds"]), about)
        return contrasts[key]

    def section(title, header, rows, note=""):
        """A titled table (none where no row), then its note."""
        md.append(f"## {title}\n")
        if rows:
            md.append("| " + " | ".join(header) + " |\n|" + "---|" * len(header))
            md.extend("| " + " | ".join(r) + " |" for r in rows)
            md.append("")
        md.append((note + "\n") if note else "")

    rows = []
    for m in wam.MODES:
        for f in (FEW_SHOT, 1.0):
            g = tables["table1"][(m, f)]
            res["groups"][f"table1/{m}@{f:g}"] = group(g)
            rows.append([m, f"{100 * f:g}%"] + [_fmt(group(g, task=t)) for t in tasks]
                        + [_fmt(group(g)), f"{PAPER['table1'][(m, f)]}"])
    section("Table 1: success, few-shot (10% of the demos) and full", ["mode", "demos"] + tasks + ["average", "paper"],
            rows)
    px = list(xarm_env.PERTURBATIONS)
    for sev in b["severities"]:
        rows = []
        for m in wam.MODES:
            first = tables["table1"][(m, 1.0)][:1]
            vals = [group(first, ("table2", f"{sev:g}", x)) for x in px] + [group(first, ("table2", f"{sev:g}"))]
            res["groups"][f"table2/{m}@{sev:g}"] = vals[-1]
            rows.append([m] + [_fmt(v) for v in vals]
                        + ([" / ".join(f"{PAPER['table2'][m][x]}" for x in px + ["total"])] if sev == 1 else []))
        section(f"Table 2: zero-shot robustness, severity {sev:g} (full data, training seed {b['seeds'][0]})",
                ["mode"] + px + ["total"] + (["paper (LIBERO-Plus)"] if sev == 1 else []), rows,
                f"{b['perturb_episodes']} episodes per task, mode and perturbation.")
    lawa = tables["table1"][("lawa", 1.0)]
    rows = [["unperturbed", _fmt(group(lawa)), "", f"{PAPER['table3']['unperturbed']}"]]
    for row in TABLE3_ROWS:  # each row's cost: unperturbed - row, paired on the same episodes
        c = contrast([(1, lawa, ("success",)), (-1, lawa, ("table3", row))])
        cost = "—" if c is None else f"{_contrast(c)}, over {c['interval']}"
        rows.append([row, _fmt(group(lawa, ("table3", row))), cost, f"{PAPER['table3'].get(row, '')}"])
    section("Table 3: LAWA's latent state perturbed, or the expert's true future latents (oracle)",
            ["latent input", "LAWA", "cost (unperturbed - row)", "paper"], rows)
    t4 = tables["table4"]
    rows = [[m, f"{100 * f:g}%", _fmt(group(t4[(m, f, False)])), _fmt(group(t4[(m, f, True)])),
             f"{PAPER['table4_noego'][(m, f)]} / {PAPER['table1'][(m, f)]}"] for m in wam.MODES for f in (FEW_SHOT, 1.0)]
    section("Table 4: egocentric pre-training", ["mode", "demos", "without ego", "with ego", "paper (without / with)"],
            rows)
    lat_path = os.path.join(cell_dir, "table5_latency.json")
    if os.path.exists(lat_path):
        lat = files.read_json(lat_path)
        res["table5"] = lat
        rows = [[f"batch {k[1:]}"] + [f"{r[m + '_ms']:.1f}" for m in wam.MODES] + [f"{r['lawa_ms'] / r['joint_ms']:.3f}",
                                                                    f"{r['lawa_ms'] / r['fast_ms']:.3f}"]
                for k, r in lat.items()]
        r = lat["b1"]
        rows.append(["GFLOP per chunk, batch 1"] + [f"{r[m + '_gflop']:.3f}" for m in wam.MODES]
                    + [f"{r['lawa_gflop'] / r['joint_gflop']:.3f}", f"{r['lawa_gflop'] / r['fast_gflop']:.3f}"])
        p = PAPER["table5_ms"]
        rows.append(["paper (A800, ms)"] + [f"{p[m]}" for m in wam.MODES]
                    + [f"{p['lawa'] / p['joint']:.3f}", f"{p['lawa'] / p['fast']:.3f}"])
        section("Table 5: latency per action chunk (this CPU)",
                ["batch", "fast ms", "joint ms", "lawa ms", "LAWA/Joint", "LAWA/Fast"], rows)
    rows = [[row] + [_fmt(group(tables["table6"][(row, f)])) for f in (FEW_SHOT, 1.0)]
            + [" / ".join(f"{v}" for v in PAPER["table6"][row])] for row, _, _ in TABLE6_ROWS]
    section("Table 6: components (LA latent action, EP ego pre-training, auxiliary loss)",
            ["row", "few-shot", "full", "paper (few-shot / full)"], rows)
    t7 = tables["table7"]
    rows = [[m, f"{100 * f:g}%"] + [_fmt(group(t7[(m, f)], task=t)) for t in tasks]
            + [_fmt(group(t7[(m, f)])), f"{PAPER['table7'][(m, f)]}"] for m in ("fast", "lawa") for f in DATA_SCALE]
    section("Table 7: shares of the demos (the paper's real-robot table: Gear, Battery, Block, Laboratory)",
            ["mode", "demos"] + tasks + ["average", "paper (average)"], rows,
            "`tower` (two transfers in a fixed order) stands for Block and Laboratory, `insert` for Gear and Battery.")
    rows = [[m, f"{100 * f:g}%"] + [_fmt(group(tables["figure5"][(m, f, e)])) for e in EGO_SCALE]
            for m in ("fast", "lawa") for f in (FEW_SHOT, 1.0)]
    section("Figure 5: shares of the egocentric clips", ["mode", "demos"] + [f"{100 * e:g}% ego" for e in EGO_SCALE],
            rows, "The paper, from 10% to 100% of the clips: LAWA 77.2 -> 80.8 (full data) and 61.6 -> 65.6 "
                  "(few-shot); Fast-WAM gains 1.0 and 1.1.")
    tiles = [loaded[tables["table1"][(m, 1.0)][0]].get("figure4") for m in ("fast", "lawa")
             if tables["table1"][(m, 1.0)][0] in loaded]
    tiles = [t for t in tiles if t]
    if len(tiles) == 2:
        import cv2
        rows_img = [cv2.imread(os.path.join(cell_dir, t))[..., ::-1] for t in tiles]
        figure4.write_attention(rows_img, os.path.join(out, "figure4_attention.png"))
        md.append("## Figure 4: attention of the action tokens over the base camera\n\n![Fast-WAM (top) and LAWA "
                  "(bottom) on the same expert-driven states](figure4_attention.png)\n")
    rows = []
    order = [f"Table {i}" for i in range(1, 8)] + ["Figure 4", "Figure 5"]
    for table, claim, terms, paper in sorted(claims(tables), key=lambda c: order.index(c[0])):
        c = contrast(terms, ABOUT.get(table, ()))
        res["claims"].append({"table": table, "claim": claim, "paper": paper, **(c or {})})
        if c is None:
            rows.append([table, claim, "—", "", "", "" if paper is None else f"{paper:+.1f}", "not run yet"])
        else:
            each = "; ".join(_contrast({"mean": m, "ci95": ci}) for m, ci in zip(c["per_seed"], c["per_seed_ci95"]))
            rows.append([table, claim, _contrast(c), c["interval"], each if len(c["per_seed"]) > 1 else "",
                         "" if paper is None else f"{paper:+.1f}", verdict(c, paper)])
    section("The paper's orderings, paired on the same episodes", ["table", "claim", "ours (points)", "interval over",
                                                                    "each seed (episodes)", "paper", "verdict"], rows,
            "A claim is its contrast in points of success (A - B; Table 4's 'more than': a difference of the two "
            "differences), on the same test episodes: over two or more training seeds a 95% t-interval of the "
            "per-seed contrasts, for one seed a 95% paired bootstrap over episodes (resampled within each task). "
            "'Each seed' gives every training seed's own contrast with that paired bootstrap, in seed order. "
            "Reproduced: the interval lies above 0; not reproduced: below 0; smaller than the paper's: it includes 0 "
            "and lies below the paper's contrast; unsettled: it includes both; one seed: a single training seed, "
            "whose interval over episodes says nothing about retraining, so no verdict.")
    shared = {}  # (kind, hash) -> the cells trained from that checkpoint
    for n, c in sorted(loaded.items()):
        for kind, parent in (c.get("parents") or {}).items():
            shared.setdefault((kind, parent["sha256"][:12]), []).append(n)
        if c.get("code"):
            shared.setdefault(("code", c["code"]), []).append(n)
    note = (f"{len(loaded) - sum(1 for c in loaded.values() if c.get('parents'))} cell(s) made before cells "
            f"recorded their parts and code. A claim's cells share every part but those it is about (Tables 4, 6, "
            f"Figure 5: the tokenizer and video expert), and the code: `code` hashes the files that decide "
            f"an outcome (`OUTCOME_FILES`, comments and docstrings left out).")
    rows = [[k, h, ", ".join(ns)] for (k, h), ns in sorted(shared.items())]
    section("Pre-trained parts and code: which cells share them", ["part", "sha256", "cells"], rows, note)
    timing_path = os.path.join(out, "timing.json")
    if os.path.exists(timing_path):
        timing = files.read_json(timing_path)
        tr = sum(v for k, v in timing.items() if k.startswith(("pretrain ", "train ")))
        ev = sum(v for k, v in timing.items() if k.startswith("eval "))
        res["timing_h"] = {"train": tr / 3600, "eval": ev / 3600}
        elapsed = ""
        if "elapsed" in timing:  # with cells at once (--jobs), less than the jobs' sum
            res["timing_h"]["elapsed"] = timing["elapsed"] / 3600
            elapsed = f"; the commands' own wall-clock {timing['elapsed'] / 3600:.2f} h"
        md.append(f"Wall-clock of the study's jobs (`timing.json`, summed over every run of the command): "
                  f"{(tr + ev) / 3600:.2f} h, training {tr / 3600:.2f} h, evaluation {ev / 3600:.2f} h{elapsed}.\n")
    text = "\n".join(md) + "\n"
    if readme:
        base = os.path.basename(os.path.normpath(out))
        listed = f"{len(commits)} commit(s), listed in `{base}/study.md`"
        earlier = "".join(f" Earlier study, other defaults, not mixed in: `{os.path.join(base, a['folder'])}/`."
                          for a in res["archived"])
        files.replace_block(readme, README_BEGIN, README_END,
                            _readme_block(f"**{title}.** {made(listed)}.{earlier}", res))
    files.write_text(os.path.join(out, "study.md"), text)
    files.write_json(os.path.join(out, "study.json"), res)
    _plot(out, res["groups"], tables, group)
    print(text)
    return res


README_BEGIN = "<!-- study.py writes from here to its end marker: python experiments/study.py --report -->"
README_END = "<!-- end of study.py's block -->"


def _readme_block(header, res):
    """The README's part of the report: the one-line answer, then one row per ordering
    (the groups' tables are study.md's)."""
    if "timing_h" in res:
        t = res["timing_h"]
        header += (f" Wall-clock of its jobs: {t['train'] + t['eval']:.2f} h (training {t['train']:.2f} h, "
                   f"evaluation {t['eval']:.2f} h)" + (f"; the commands' own {t['elapsed']:.2f} h (cells at once)."
                                                         if "elapsed" in t else "."))
    lines = textwrap.wrap(header, 100, break_on_hyphens=False)
    run = [c for c in res["claims"] if "mean" in c]
    if run:
        words = [verdict(c, c["paper"]) for c in run]
        counts = ", ".join(f"{words.count(w)} {w}" for w in VERDICTS if w in words)
        rest = "" if len(run) == len(res["claims"]) else ", the rest not run yet"
        lines += [""] + textwrap.wrap(f"**The answer**: of the paper's {len(res['claims'])} orderings, {len(run)} "
                                      f"have run{rest}: {counts} (paired on the same episodes; per table: "
                                      f"`results/study.md`).", 100) + ["",
                  "| table | claim | ours (points) [95% interval] | over | paper | verdict |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {c['table']} | {c['claim']} | {_contrast(c)} | "
                  f"{c['interval'].replace('training seeds', 'seeds').replace('episodes (one seed)', 'episodes')} | "
                  f"{'' if c['paper'] is None else format(c['paper'], '+.1f')} | {w} |" for c, w in zip(run, words)]
    return "\n".join(lines)


def _plot(out, groups, tables, group):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for m in wam.MODES:
        pts = [(f, groups.get(f"table1/{m}@{f:g}")) for f in (FEW_SHOT, 1.0)]
        pts = [(f, v) for f, v in pts if v]
        if pts:
            axes[0].errorbar([100 * f for f, _ in pts], [v["mean"] for _, v in pts],
                             [np.ptp(v["per_seed"]) / 2 for _, v in pts], marker="o", capsize=3, label=m)
    axes[0].set(xlabel="demos used (%)", ylabel="success (%)", title="Table 1 (bars: half the seeds' range)",
                xscale="log")
    for m in ("fast", "lawa"):
        pts = [(f, group(tables["table7"][(m, f)])) for f in DATA_SCALE]
        pts = [(f, v) for f, v in pts if v]
        if pts:
            axes[1].plot([100 * f for f, _ in pts], [v["mean"] for _, v in pts], marker="o", label=m)
    axes[1].set(xlabel="demos used (%)", ylabel="success (%)", title="Table 7")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    files.save_figure(fig, os.path.join(out, "study.png"))


# What a study leaves in its --out beside the log: moved together by `--archive`.
STUDY_OUTPUTS = ("cells", "runs", "logs", "timing.json", "study.md", "study.json", "study.png",
                 "figure4_attention.png")


def archive(out, label):
    """Move a finished study's outputs into <out>/archive/<label>/, so that a study at new
    defaults starts from no cells and no checkpoints (a policy left in runs/ would be
    resumed as finished) and the report never mixes the two. Returns the folder."""
    if not label or os.sep in label or label.startswith("."):
        raise ValueError(f"--archive needs a folder name such as 2026-12-24_previous-defaults, got {label!r}")
    dest = os.path.join(out, "archive", label)
    if os.path.exists(dest):
        raise ValueError(f"{dest} exists already: name another folder")
    present = [n for n in STUDY_OUTPUTS if os.path.exists(os.path.join(out, n))]
    if "cells" not in present:
        raise FileNotFoundError(f"{os.path.join(out, 'cells')} is missing: nothing to archive")
    os.makedirs(dest)
    for n in present:
        os.replace(os.path.join(out, n), os.path.join(dest, n))
    return dest


def archived(out):
    """The earlier studies under <out>/archive/: (folder, number of cells), oldest name first."""
    root = os.path.join(out, "archive")
    found = []
    for label in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        cells = os.path.join(root, label, "cells")
        if os.path.isdir(cells):
            found.append((os.path.join(root, label), sum(f.endswith(".json") and not f.startswith("table5")
                                                         for f in os.listdir(cells))))
    return found


def main(argv=None):
    p = argparse.ArgumentParser(description="Train and evaluate every table and figure of the paper.")
    p.add_argument("--budget", default="default", choices=sorted(STUDY_BUDGETS),
                   help="default: the README's defaults on the test seeds; full: the same at train.py's "
                        "--preset full; tiny: the tests'")
    p.add_argument("--out", default="results", help="output directory (runs/, cells/, study.md, study.json)")
    p.add_argument("--data", default="data", help="data root (collected there when missing)")
    p.add_argument("--cells", default="", help="comma-separated cells of the plan to run (default: all; see --list)")
    p.add_argument("--list", action="store_true", help="print the plan's cells and what each one feeds, and exit")
    p.add_argument("--report", action="store_true", help="only write the report from the finished cells")
    p.add_argument("--archive", default="", metavar="NAME",
                   help="move the finished study (cells, runs, report) into <out>/archive/NAME/ and exit: "
                        "a study at new defaults starts from none")
    p.add_argument("--jobs", type=int, default=1, help="cells trained and evaluated at once, each in a process of "
                   "one thread (2 on 2 cores: more steps per second between them than one job of two threads)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # a child of --jobs: its cells only
    p.add_argument("--allow-dirty", action="store_true", help="run from a tree with uncommitted changes (the cells "
                   "record the commit as <hash>-dirty)")
    p.add_argument("--readme", default=None,
                   help="README whose study block the report rewrites ('' for none; default: the repository's "
                        "README.md when a budget other than tiny writes to the repository's results/)")
    a = p.parse_args(argv)
    if a.readme is None:
        a.readme = (os.path.join(ROOT, "README.md") if a.budget != "tiny"
                    and os.path.abspath(a.out) == os.path.join(ROOT, "results") else "")
    try:
        if a.archive:
            print(f"archived into {archive(a.out, a.archive)}")
            return 0
        if a.readme and not a.list:
            files.text_around_block(a.readme, README_BEGIN, README_END)  # fails now, not after hours of training
        if a.list:
            b = STUDY_BUDGETS[a.budget]
            cells, tables, evals = study_plan(b["seeds"], b["ablation_seeds"])
            feeds = {n: sorted({t for t, g in tables.items() for names in g.values() if n in names} | set(evals[n]))
                     for n in cells}
            done = lambda n: "done" if os.path.exists(os.path.join(a.out, "cells", n + ".json")) else ""
            print("\n".join(f"{n}\t{', '.join(feeds[n])}\t{done(n)}" for n in cells))
            return 0
        if a.report:
            report(a.out, a.budget, a.readme)
            return 0
        if a.jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {a.jobs}")
        return study(a.out, a.budget, a.data, [c for c in a.cells.split(",") if c], a.readme, a.allow_dirty,
                     a.jobs, a.worker)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
