"""Where the long tasks break, measured from hand-off states instead of resets: the
tower after its first placement, insert with the peg held off the hole's axis.

  python experiments/hand_off.py --runs runs --modes lawa --episodes 20

tower: the scripted expert drives each validation seed until its first placement stands
and the gripper has risen from it (the first step of the second transfer). From there:
does the policy's first chunk head for the blue block (the cosine between the chunk's
horizontal displacement and the direction to blue above 0.5), and does the policy, in
closed loop for the rest of the episode, finish the tower?
insert: the expert carries the peg to 3 cm above the fixture, d mm off the hole's axis
(d = 5, 10, 15 mm, one direction per seed). From there: does the first chunk point back
to the axis (cosine above 0.5), and does the policy then insert the peg?
"""
import argparse
import json
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import evaluate  # noqa: E402
import experts  # noqa: E402
import files  # noqa: E402
import scene
import xarm_env  # noqa: E402

OFFSETS_MM = (5, 10, 15)


def _cos(u, v):
    return float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v) + 1e-9))


def tower_hand_off(env, seed):
    """The expert's tower up to the second transfer's first step; the observation there
    (None if the expert did not get there)."""
    obs, _ = env.reset(seed=seed)
    expert = experts.Expert(env)
    for _ in range(env.max_steps):
        if expert.stage == 6:
            return obs
        obs, _, _, truncated, _ = env.step(expert.act())
        if truncated:
            break
    return None


def insert_hand_off(env, seed, offset_mm):
    """The expert's insert with its carry ending 3 cm above the hole, `offset_mm` off its
    axis in a direction drawn from the seed; the observation there and the aimed offset (m)."""
    obs, _ = env.reset(seed=seed)
    expert = experts.Expert(env)
    angle = np.random.default_rng(seed).uniform(0, 2 * math.pi)
    offset = offset_mm / 1000 * np.array([math.cos(angle), math.sin(angle)])
    _, goal, grip, _, slope, _ = expert.plan[3]  # the carry over the hole
    expert.plan[3] = ("move", lambda: (goal()[0] + np.r_[offset, 0.03], goal()[1]), grip, 0.0, slope, 0.002)
    expert.plan[4] = ("grip", 1, lambda: False)  # there, keep holding (the plan's release would drop the peg)
    for _ in range(env.max_steps):
        if expert.stage >= 4:
            return obs, offset
        obs, _, _, truncated, _ = env.step(expert.act())
        if truncated:
            break
    return None, offset


def finish(model, env, obs, generator):
    """The policy in closed loop from here until success or the episode's step limit."""
    while True:
        chunk = model.predict_action_chunk(obs, obs["instruction"], generator=generator)[0]
        for a in chunk[:evaluate.EXEC_STEPS]:
            obs, _, _, truncated, info = env.step(a)
            if info["is_success"]:
                return True
            if truncated:
                return False


def measure(models, episodes, seed0):
    """{mode: {"tower": {...}, "insert_<d>mm": {...}}}: the share of first chunks heading
    the right way and the share of episodes finished from the hand-off, with counts."""
    out = {m: {} for m in models}
    cases = [("tower", None)] + [("insert", d) for d in OFFSETS_MM]
    for task, d in cases:
        env = xarm_env.make_env(task)
        name = task if d is None else f"{task}_{d}mm"
        for m, model in models.items():
            heads, done = [], []
            for seed in range(seed0, seed0 + episodes):
                if task == "tower":
                    obs = tower_hand_off(env, seed)
                    want = None if obs is None else env.body_pose(f"block_{scene.TOWER[2]}")[0][:2] - env.tcp_pos[:2]
                else:  # back to the axis from where the peg is (it hangs a few mm from where it was aimed)
                    obs, _ = insert_hand_off(env, seed, d)
                    want = env.model.body_pos[env.model.body("fixture").id][:2] - env.body_pose("peg")[0][:2]
                if obs is None:
                    continue
                g = torch.Generator().manual_seed(seed)
                chunk = model.predict_action_chunk(obs, obs["instruction"], generator=g)[0]
                heads.append(_cos(chunk[:, :2].sum(0), want) > 0.5)
                done.append(finish(model, env, obs, g))
            out[m][name] = {"n": len(heads), "heads_right_pc": 100 * float(np.mean(heads)) if heads else None,
                            "finished_pc": 100 * float(np.mean(done)) if done else None}
        env.close()
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", default="runs", help="directory holding runs/<mode>/ckpt.pt")
    p.add_argument("--modes", default="lawa", help="comma-separated modes")
    p.add_argument("--episodes", type=int, default=20, help="validation seeds per case")
    p.add_argument("--seed", type=int, default=xarm_env.EVAL_SEED_OFFSET, help="first validation seed")
    p.add_argument("--out", default="", help="output directory (default <runs>/eval)")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    try:
        models = evaluate.find_policies(a.runs, [m for m in a.modes.split(",") if m])
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    res = measure(models, a.episodes, a.seed)
    cases = list(next(iter(res.values())))
    print("| policy | " + " | ".join(cases) + " |\n|---|" + "---|" * len(cases))
    for m, r in res.items():
        print(f"| {m} | " + " | ".join(f"heads {c['heads_right_pc']:.0f}%, finishes {c['finished_pc']:.0f}% (n {c['n']})"
                                     if c["n"] else "n 0" for c in r.values()) + " |")
    out = a.out or os.path.join(a.runs, "eval")
    os.makedirs(out, exist_ok=True)
    files.write_json(os.path.join(out, "hand_off.json"), res)
    if a.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
