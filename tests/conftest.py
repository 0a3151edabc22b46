"""Shared fixtures: a tiny dataset (2 demos per task, 3 ego clips), built once."""
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
os.environ.setdefault("MUJOCO_GL", "egl")


def run_script(*args, timeout=300, check=True):
    """Run one of the project's scripts as a user would, in a subprocess."""
    p = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONUNBUFFERED="1"))
    if check and p.returncode != 0:
        raise AssertionError(f"{args} exited {p.returncode}\nstdout:\n{p.stdout[-3000:]}\nstderr:\n{p.stderr[-3000:]}")
    return p


@pytest.fixture(autouse=True)
def close_envs(monkeypatch):
    """Every env a test makes through make_env is closed when the test ends: a renderer's
    EGL context left to the garbage collector can break another test's live env."""
    import xarm_env
    made, make = [], xarm_env.make_env
    monkeypatch.setattr(xarm_env, "make_env", lambda *a, **k: made.append(make(*a, **k)) or made[-1])
    yield
    for env in made:
        env.close()  # idempotent: a test may have closed it already


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    import egocentric
    import experts
    root = tmp_path_factory.mktemp("data")
    experts.collect_demos(str(root / "robot"), episodes_per_task=2, progress=False)
    egocentric.collect_ego(str(root / "ego"), episodes=3, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_runs(tiny_data, tmp_path_factory):
    """Tiny tokenizer, video expert and all three policies, trained by train.py."""
    runs = tmp_path_factory.mktemp("runs")
    for mode in ("lawa", "fast", "joint"):
        run_script("train.py", "--mode", mode, "--preset", "tiny", "--data", str(tiny_data), "--runs", str(runs))
    return runs
