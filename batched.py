"""Batched closed-loop rollouts: N environments side by side, one batched policy call
per chunk, the environments stepped in worker processes. evaluate.py's rollout() is
one episode of the same loop, written out; this file runs many of them at once with
the same outcome per seed (tests/test_batched_eval.py).
"""
import time
import warnings

import numpy as np
import torch

import experts
import xarm_env

NUM_ENVS = 50          # episodes side by side (--num-envs): the fastest of 8, 16, 25, 50 on 2 cores
WORKERS = 2            # processes stepping the environments (--workers): 2 beat 0 and 4 on 2 cores
EXEC_STEPS = 2         # actions executed per predicted chunk of 8 (receding horizon: re-plan often, for the fine tasks)


# ----------------------------------------------------------------------------
# Rollouts: N environments side by side, one batched policy call per chunk
# ----------------------------------------------------------------------------
# CPU kernels pick their algorithm by the number of rows: a convolution at batch 1,
# a matrix product of 1-3 rows, or the last rows of a batch that is not a multiple of 4
# sum in another order than the rest, and a closed loop amplifies that 1e-6 into
# another episode. Every policy call therefore pads its batch to a multiple of
# ROW_BLOCK rows (copies of its last row): then the kernels measured here give a row
# the same bits at any batch size and any position in it (tests/test_batched_eval.py),
# so an episode's outcome does not depend on which episodes share its batch.
ROW_BLOCK = 4


def env_result(env, seed=None, action=None):
    """Reset `env` to `seed`, or step it with `action`: what an Episode reads."""
    if action is None:
        obs, _ = env.reset(seed=seed)
        success, unstable, truncated = False, False, False
    else:
        obs, _, _, truncated, info = env.step(action)
        success, unstable = bool(info["is_success"]), bool(info.get("unstable"))
    return {"obs": obs, "success": success, "unstable": unstable, "truncated": bool(truncated),
            "grasp": env.grasp_target(), "stage": env.tower_stage() if env.task == "tower" else None,
            "render_s": env.render_seconds}


def _env_command(envs, options, slot, cmd):
    """(task, "reset", seed), (task, "step", action) or (task, "future", (horizon, stride))
    for the env of (slot, task), made on first use and kept in `envs` -> what the rollout
    loop reads. "future" is Table 3's oracle look-ahead: an expert built from the live
    scene (`Expert.from_scene`: nothing carried over from earlier steps), run noise-free."""
    task, kind, arg = cmd
    if (slot, task) not in envs:
        envs[slot, task] = xarm_env.make_env(task, masks=False, **options)
    env = envs[slot, task]
    if kind == "future":  # the env is left as it was
        return {"future": experts.expert_future(env, experts.Expert.from_scene(env), *arg)}
    return env_result(env, seed=arg) if kind == "reset" else env_result(env, action=arg)


def _release(envs, task):
    for key in [k for k in envs if k[1] == task]:
        envs.pop(key).close()


def _env_worker(conn, options):
    """A worker process: answers lists of (slot, command) for its envs; ("release", task)
    closes that task's envs; None ends it."""
    torch.set_num_threads(1)
    envs = {}
    try:
        while (msg := conn.recv()) is not None:
            if msg[0] == "release":
                _release(envs, msg[1])
            else:
                conn.send([(i, _env_command(envs, options, i, c)) for i, c in msg])
    finally:
        for env in envs.values():
            env.close()


class EnvPool:
    """Environments by slot (one per slot and task, made on first use), stepped in this
    process (workers = 0) or in `workers` processes, slot i in process i % workers.
    run({slot: (task, kind, arg)}) returns {slot: result}; a result does not depend on
    where its env lives. One pool serves every task and mode of an evaluation."""

    def __init__(self, workers=0, **options):
        self.workers, self.options, self.conns, self.procs, self.envs = workers, options, [], [], {}
        if workers:
            import multiprocessing as mp
            ctx = mp.get_context("spawn")  # a fresh process: no inherited GL context
            for _ in range(workers):
                a, b = ctx.Pipe()
                p = ctx.Process(target=_env_worker, args=(b, options), daemon=True)
                p.start()
                self.conns.append(a)
                self.procs.append(p)

    def run(self, cmds):
        if not self.workers:
            return {i: _env_command(self.envs, self.options, i, c) for i, c in cmds.items()}
        parts = [[(i, c) for i, c in cmds.items() if i % self.workers == w] for w in range(self.workers)]
        for conn, part in zip(self.conns, parts):
            if part:
                conn.send(part)
        return {i: r for conn, part in zip(self.conns, parts) if part for i, r in conn.recv()}

    def release(self, task):
        """Close a task's envs (each holds a renderer) once its episodes are done."""
        _release(self.envs, task)
        for conn in self.conns:
            conn.send(("release", task))

    def close(self):
        for env in self.envs.values():
            env.close()
        self.envs = {}
        for conn in self.conns:
            conn.send(None)
        for p in self.procs:
            p.join(timeout=10)
        self.conns, self.procs = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def policy_chunks(model, observations, generators, latent_view=None, latent=None):
    """One batched policy call: a list of observations -> action chunks (n, H, A).
    Row i's noise comes from generators[i]; the batch is padded to a multiple of ROW_BLOCK.
    latent_view(generators, latent) -> wam.sample's latent_view (Table 3; evaluate.py's
    LATENT_VIEWS), given the oracle's latent actions (n, F, L, d_q) where there are any."""
    n = len(observations)
    pad = -n % ROW_BLOCK
    rows = observations + [observations[-1]] * pad
    gens = list(generators) + [torch.Generator().manual_seed(0) for _ in range(pad)]
    obs = {k: np.stack([o[k] for o in rows]) for k in ("base", "wrist", "state")}
    if latent is not None:
        latent = torch.cat([latent, latent[-1:].expand(pad, *latent.shape[1:])])
    view = latent_view(gens, latent) if latent_view is not None else None
    return model.predict_action_chunk(obs, [o["instruction"] for o in rows], generator=gens, latent_view=view)[:n]


class Episode:
    """One closed-loop episode's state in a slot of the pool."""

    def __init__(self, task, seed, first, record):
        self.task, self.seed, self.record = task, seed, record
        self.generator = torch.Generator().manual_seed(seed)  # the policy's noise: the episode's own
        self.obs, self.start, self.grasp = first["obs"], first["grasp"], first["grasp"]
        self.queue, self.frames, self.t = [], [], 0
        self.close_xy, self.moved, self.grip = None, 0.0, -1.0  # grasp diagnostics; the env resets the gripper open
        self.stage = first["stage"]  # tower: the most placements that ever stood (None for other tasks)
        self.success, self.unstable = False, False

    def next_action(self):
        action = self.queue.pop(0)
        if self.record:
            self.frames.append(np.concatenate([self.obs["base"], self.obs["wrist"]], 1))
        if self.close_xy is None and action[4] > 0 >= self.grip:  # the first closing of the gripper; state[:3]: tool centre
            self.close_xy = float(np.linalg.norm(self.obs["state"][:2] - self.grasp[:2]))
        self.grip = action[4]
        return action

    def observe(self, r):
        """Take one step's result; True when the episode has ended."""
        self.t += 1
        self.obs, self.grasp = r["obs"], r["grasp"]
        # How far the grasp target has been carried: lifted (objects) or pulled (the handle, in xy: the cabinet turns).
        d = r["grasp"] - self.start
        self.moved = max(self.moved, float(np.linalg.norm(d[:2]) if self.task == "drawer" else abs(d[2])))
        if r["stage"] is not None:
            self.stage = max(self.stage, r["stage"])
        if r["unstable"]:
            warnings.warn(f"{self.task} seed {self.seed}: physics went unstable; counted as a failure")
            self.unstable = True
        self.success = r["success"] and not r["unstable"]
        done = r["unstable"] or r["success"] or r["truncated"]
        if done and self.record:
            self.frames.append(np.concatenate([self.obs["base"], self.obs["wrist"]], 1))
        return done

    def result(self):
        # close_xy_mm: horizontal distance from the tool centre to the grasp target when the
        # gripper first closes (None: it never closed); moved_mm: how far the target rose
        # (the handle: how far it was pulled). They say where a failure happened.
        return {"success": self.success, "steps": self.t, "unstable": self.unstable,
                "frames": self.frames if self.record else None,
                "close_xy_mm": None if self.close_xy is None else round(1000 * self.close_xy, 1),
                "moved_mm": round(1000 * self.moved, 1), "stage": self.stage,
                "end_mm": [round(1000 * float(v), 1) for v in self.obs["state"][:3]]}  # where the tool centre stopped


def rollouts(model, task, seeds, perturbation="none", severity=1.0, latent_view=None, record=(),
             exec_steps=EXEC_STEPS, num_envs=None, workers=0, timing=None, on_done=None, pool=None, oracle=None):
    """Closed-loop episodes of one task from `seeds`, `num_envs` at a time. All live
    episodes share one policy call per chunk; an ended episode's slot takes the next
    seed at the next chunk boundary. Each episode's outcome depends only on its seed
    (its layout, and its policy noise from a generator seeded by it), not on N or on
    `workers`. latent_view: see policy_chunks (Table 3). oracle: base-camera futures
    (n, F+1, H, W, 3) uint8 -> latent actions (n, F, L, d_q), handed to latent_view at
    every chunk (Table 3's oracle rows). record: seeds to keep frames of. timing: a dict
    that collects policy / env / render (/ oracle) seconds. pool: an EnvPool of this
    perturbation to reuse (else one is made and closed). Returns results in the order
    of `seeds`."""
    seeds, n = list(seeds), max(1, min(num_envs or NUM_ENVS, len(seeds)))
    own = pool is None
    pool = EnvPool(workers, perturbation=perturbation, severity=severity) if own else pool
    slots, pending, results = [None] * n, list(seeds), {}
    clock = timing if timing is not None else {}
    render0 = {}  # each slot's env's render_seconds at its last result: the clock adds the difference

    def count_render(i, r):
        clock["render_s"] = clock.get("render_s", 0.0) + r["render_s"] - render0.get(i, 0.0)
        render0[i] = r["render_s"]

    try:
        while pending or any(slots):
            # Chunk boundary: every live episode has executed its chunk; free slots refill.
            free = {i: (task, "reset", pending.pop(0)) for i in range(n) if slots[i] is None and pending}
            t0 = time.perf_counter()
            for i, r in pool.run(free).items():
                slots[i] = Episode(task, free[i][2], r, free[i][2] in record)
                count_render(i, r)
            t1 = time.perf_counter()
            live = [i for i in range(n) if slots[i] is not None]
            latent = None
            if oracle is not None:  # the expert's look-ahead and its tokenization, outside the policy's time
                cfg = model.cfg
                futures = pool.run({i: (task, "future", (cfg.horizon, cfg.video_stride)) for i in live})
                latent = oracle(np.stack([futures[i]["future"] for i in live]))
            t_oracle = time.perf_counter()
            chunks = policy_chunks(model, [slots[i].obs for i in live], [slots[i].generator for i in live], latent_view,
                                   latent)
            t2 = time.perf_counter()
            for i, chunk in zip(live, chunks):
                slots[i].queue = list(chunk[:exec_steps])
            for _ in range(exec_steps):
                step = {i: (task, "step", slots[i].next_action()) for i in live if slots[i] is not None}
                for i, r in pool.run(step).items():
                    count_render(i, r)
                    if slots[i].observe(r):
                        results[slots[i].seed] = slots[i].result()
                        if on_done is not None:
                            on_done(results[slots[i].seed])
                        slots[i] = None
            t3 = time.perf_counter()
            clock["policy_s"] = clock.get("policy_s", 0.0) + t2 - t_oracle
            if oracle is not None:
                clock["oracle_s"] = clock.get("oracle_s", 0.0) + t_oracle - t1
            clock["env_s"] = clock.get("env_s", 0.0) + (t1 - t0) + (t3 - t2)
            clock["policy_calls"] = clock.get("policy_calls", 0) + 1
            clock["policy_rows"] = clock.get("policy_rows", 0) + len(live)
    finally:
        if own:
            pool.close()
        else:
            pool.release(task)
    return [results[s] for s in seeds]
