"""Intervals and paired comparisons of success rates: every sentence of the README
that says one mode beats another cites one of these (Experiments' tables compare
modes on the same episode seeds).

  * `wilson_interval`: a success rate's 95% interval;
  * `paired_difference`: A - B on the same episodes, a paired-bootstrap interval
    (episodes resampled within each task) and McNemar's exact p;
  * `bootstrap_mean`: a mean's bootstrap replicates, resampled within tasks (the study's contrasts);
  * `seed_interval`: the mean over training seeds with a t-interval;
  * `compare`: evaluate.py --compare, two result files (or one per training seed a side).
"""
import math
import os

import numpy as np

import files


def wilson_interval(successes, n, z=1.96):
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


# Two-sided 95% quantiles of Student's t for 1-30 degrees of freedom (beyond: the normal's 1.96).
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def mcnemar_exact(b, c):
    """Two-sided exact McNemar p-value from the discordant pairs: b episodes won by A
    only, c by B only (under the null each discordant pair is a fair coin)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired_difference(a, b, n_boot=10_000, seed=0):
    """Success of A minus B (percentage points) on the same episodes: a, b are lists of
    records, paired by (task, seed, perturbation). Per task and on average: the
    difference, a 95% paired-bootstrap interval (episodes resampled within each task,
    so every task keeps its weight), the discordant pairs and McNemar's exact p."""
    key = lambda r: (r["task"], r["seed"], r.get("perturbation", "none"))
    A, B = {key(r): bool(r["success"]) for r in a}, {key(r): bool(r["success"]) for r in b}
    if len(A) != len(a) or len(B) != len(b):
        raise ValueError("a result file holds an episode twice: select one mode or intervention with @key=value")
    if set(A) != set(B):
        only = sorted(set(A) ^ set(B))[:3]
        raise ValueError(f"the two sides are not on the same episodes ({len(A)} and {len(B)} episodes; "
                         f"e.g. {only} is on one side only)")
    rng = np.random.default_rng(seed)
    tasks = list(dict.fromkeys(k[0] for k in A))
    out, boot_sum = {}, np.zeros(n_boot)
    for task in tasks + ["average"]:
        keys = [k for k in A if task == "average" or k[0] == task]
        d = np.array([A[k] - B[k] for k in keys], float)
        if task != "average":
            boots = d[rng.integers(len(d), size=(n_boot, len(d)))].sum(1)
            boot_sum += boots
            boot = boots / len(d)
        else:
            boot = boot_sum / len(d)
        wins, losses = int((d > 0).sum()), int((d < 0).sum())
        out[task] = {"diff": 100 * float(d.mean()), "ci95": [100 * float(x) for x in np.percentile(boot, [2.5, 97.5])],
                     "a": 100 * float(np.mean([A[k] for k in keys])), "b": 100 * float(np.mean([B[k] for k in keys])),
                     "a_only": wins, "b_only": losses, "mcnemar_p": mcnemar_exact(wins, losses), "n": len(keys)}
    return out


def bootstrap_mean(d, strata, n_boot=10_000, seed=0):
    """Bootstrap replicates of d's mean, d resampled within each stratum (a task), so every
    stratum keeps its count; the study's paired contrasts use it."""
    rng, total, strata = np.random.default_rng(seed), np.zeros(n_boot), np.asarray(strata)
    for s in dict.fromkeys(strata.tolist()):
        x = d[strata == s]
        total += x[rng.integers(len(x), size=(n_boot, len(x)))].sum(1)
    return total / len(d)


def seed_interval(diffs):
    """Mean of per-training-seed differences with a 95% t-interval (None for one seed)."""
    d = np.asarray(diffs, float)
    if len(d) < 2:
        return {"mean": float(d.mean()), "ci95": None, "per_seed": d.tolist()}
    half = (T975[len(d) - 2] if len(d) - 1 <= len(T975) else 1.96) * d.std(ddof=1) / math.sqrt(len(d))
    return {"mean": float(d.mean()), "ci95": [float(d.mean() - half), float(d.mean() + half)], "per_seed": d.tolist()}


def verdict(ci, a="A", b="B"):
    """One phrase for an interval of A - B."""
    if ci is None:
        return "one seed: no seed-level interval"
    return f"{a} > {b}" if ci[0] > 0 else f"{b} > {a}" if ci[1] < 0 else "unsettled (the interval includes 0)"


def load_side(spec):
    """A side of --compare: 'FILE[,FILE...][@key=value[+key=value]]', one file per training
    seed, each an *_info.json written by this file; the filter picks records (a mode,
    an intervention). Returns [(path, info, records)]."""
    paths, _, flt = spec.partition("@")
    cond = dict(kv.split("=", 1) for kv in flt.split("+") if kv) if flt else {}
    out = []
    for path in [p for p in paths.split(",") if p]:
        if not os.path.exists(path):
            raise FileNotFoundError(f"--compare: no result file {path}")
        info = files.read_json(path)
        recs = [r for r in info.get("per_episode", []) if all(str(r.get(k)) == v for k, v in cond.items())]
        if not recs:
            raise ValueError(f"--compare: no episodes in {path} match {cond or 'the file'}")
        out.append((path, info, recs))
    return out


def compare(spec_a, spec_b, n_boot=10_000):
    """Paired comparison of two result sides (see load_side): per training seed, the
    paired difference on the same episodes; over seeds, the seed-level interval."""
    A, B = load_side(spec_a), load_side(spec_b)
    if len(A) != len(B):
        raise ValueError(f"--compare: {len(A)} files against {len(B)}; give one file per training seed on each side")
    per_seed = []
    for (pa, ia, ra), (pb, ib, rb) in zip(A, B):
        for field in ("benchmark_version", "split", "exec_steps"):
            if ia.get(field) != ib.get(field):
                raise ValueError(f"--compare: {pa} and {pb} differ in {field} ({ia.get(field)} vs {ib.get(field)})")
        per_seed.append({"a": pa, "b": pb, **paired_difference(ra, rb, n_boot)})
    tasks = [k for k in per_seed[0] if k not in ("a", "b")]
    over = {t: seed_interval([p[t]["diff"] for p in per_seed]) for t in tasks}
    name_a, name_b = (s.partition("@")[2] or "A" for s in (spec_a, spec_b))
    lines = [f"### Paired comparison: A = {spec_a}, B = {spec_b}", "",
             "| training seed | " + " | ".join(tasks) + " | McNemar p (average) |", "|---|" + "---|" * (len(tasks) + 1)]
    for i, p in enumerate(per_seed):
        lines.append(f"| {i} | " + " | ".join(f"{p[t]['diff']:+.1f} [{p[t]['ci95'][0]:+.1f}, {p[t]['ci95'][1]:+.1f}]"
                                              for t in tasks) + f" | {p['average']['mcnemar_p']:.3g} |")
    if len(per_seed) > 1:
        lines.append("| seeds (t) | " + " | ".join(f"{over[t]['mean']:+.1f} [{over[t]['ci95'][0]:+.1f}, "
                                                   f"{over[t]['ci95'][1]:+.1f}]" for t in tasks) + " | |")
    ci = over["average"]["ci95"] if len(per_seed) > 1 else per_seed[0]["average"]["ci95"]
    lines.append(f"\nA - B in points of success: per training seed a 95% paired-bootstrap interval over "
                 f"episodes; over seeds a 95% t-interval of the per-seed differences. Average: "
                 f"{verdict(ci, name_a, name_b)}.\n")
    print("\n".join(lines))
    return {"per_seed": per_seed, "over_seeds": over}
