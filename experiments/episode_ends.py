"""Where a policy's insert and tower episodes end: the simulator read at each episode's
last step (a diagnostic for the benchmark's success table, Table 1; validation seeds).

insert: the peg's distance from the hole's axis, its bottom's height, tilt, yaw modulo
90 deg, and whether a finger still touches it. tower: the stage standing at the end and
which blocks a finger touches.

    python experiments/episode_ends.py --task insert --episodes 50
"""
import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository root
import batched  # noqa: E402
import evaluate  # noqa: E402
import scene
import xarm_env  # noqa: E402


def episode_end(env):
    """The task's end state as a dict of numbers."""
    if env.task == "insert":
        p, yaw = env.body_pose("peg")
        hole = env.model.body_pos[env.model.body("fixture").id]
        R = env.data.xmat[env.model.body("peg").id].reshape(3, 3)
        return {"xy_mm": round(1000 * float(np.linalg.norm(p[:2] - hole[:2])), 1),
                "bottom_mm": round(1000 * (p[2] - scene.PEG_HALF), 1),
                "tilt_deg": round(math.degrees(math.acos(min(1.0, abs(R[2, 2])))), 1),
                "yaw_deg": round(math.degrees(scene.wrap_angle(yaw, math.pi / 2)), 1),
                "held": env._touching_fingers("peg")}
    return {"stage": env.tower_stage(), "held": [c for c in scene.TOWER if env._touching_fingers(f"block_{c}")]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="insert", choices=["insert", "tower"])
    p.add_argument("--mode", default="lawa", help="the policy under <runs>/<mode>/ckpt.pt")
    p.add_argument("--runs", default="runs")
    p.add_argument("--episodes", type=int, default=50, help="validation episodes from 1,000,000")
    a = p.parse_args(argv)
    ends, command = {}, batched._env_command

    def reading(envs, options, slot, cmd):  # the rollout loop's env call, reading the env when an episode ends
        r = command(envs, options, slot, cmd)
        env = envs[slot, cmd[0]]
        if cmd[1] == "reset":
            env.episode_seed = cmd[2]
        elif cmd[1] == "step" and (r["truncated"] or r["success"] or r["unstable"]):
            ends[env.episode_seed] = episode_end(env)
        return r
    batched._env_command = reading  # in-process envs (workers=0) only
    model = evaluate.find_policies(a.runs, [a.mode])[a.mode]
    seeds = range(xarm_env.EVAL_SEED_OFFSET, xarm_env.EVAL_SEED_OFFSET + a.episodes)
    results = batched.rollouts(model, a.task, seeds, workers=0)
    rows = [{"seed": s, "success": r["success"], "steps": r["steps"], "most_stage": r["stage"], **ends[s]}
            for s, r in zip(seeds, results)]
    for row in rows:
        print(json.dumps(row))
    fails = [r for r in rows if not r["success"]]
    summary = {"episodes": len(rows), "failures": len(fails), "failures_held": sum(bool(r["held"]) for r in fails)}
    if a.task == "insert":
        summary["failures_held_tilted_30"] = sum(bool(r["held"]) and r["tilt_deg"] > 30 for r in fails)
    else:
        summary["most_stage_counts"] = [sum(r["most_stage"] == k for r in rows) for k in range(3)]
        summary["end_stage_at_least_1"] = sum(r["stage"] >= 1 for r in rows)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
