"""The files every stage writes and reads: atomic writes (a reader never sees a
half-written file, and a failed write leaves nothing behind), JSON and text,
arrays, checkpoints and figures. A leaf: it imports no file of this project, and
every other file may import it."""
import contextlib
import glob
import json
import os
import sys

import numpy as np


@contextlib.contextmanager
def atomic_path(path):
    """A temporary name beside `path` to write to (same extension, for writers that
    pick a format by it), renamed over `path` only if the block succeeds."""
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{ext}"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text(path, text):
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)


def _not_rank_zero():
    """Under torch.distributed, only rank 0 writes a run's files (torch is not imported here for it)."""
    torch = sys.modules.get("torch")
    return torch is not None and torch.distributed.is_initialized() and torch.distributed.get_rank() != 0


def write_json(path, obj):
    if _not_rank_zero():
        return  # one writer per run
    write_text(path, json.dumps(obj, indent=2))


def read_json(path):
    with open(path) as f:
        return json.load(f)


def save_npz(path, **arrays):
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def load_episode(path):
    """One episode file (a demo or a video clip, one .npz) as a dict of arrays; a corrupt or truncated file raises."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:
        raise ValueError(f"corrupt or truncated episode file {path}: {e}") from None


def load_dataset(root):
    """All episodes of a data folder (data/robot, data/ego), sorted by episode index."""
    # A write killed outright (SIGKILL) can leave its temporary file: never an episode.
    paths = sorted(p for p in glob.glob(os.path.join(root, "episode_*.npz")) if not p.endswith(".tmp.npz"))
    if not paths:
        raise FileNotFoundError(f"no episode_*.npz files in {root}")
    return [load_episode(p) for p in paths]


def file_hash(path):
    """First 16 hex digits of a file's SHA-256: which checkpoint a result came from."""
    import hashlib
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def save_checkpoint(obj, path):
    import torch
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def load_checkpoint(path):
    """A checkpoint written by save_checkpoint; one clear error if missing or corrupt."""
    import torch
    if not os.path.exists(path):
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise ValueError(f"corrupt or unreadable checkpoint {path}: {reason}") from None


def save_figure(fig, path):
    """A matplotlib figure as PNG; the figure is closed."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def save_image(path, rgb):
    """An RGB uint8 image (H, W, 3) as PNG."""
    import cv2
    with atomic_path(path) as tmp:
        cv2.imwrite(tmp, rgb[..., ::-1])


def text_around_block(path, begin, end):
    """The text of `path` before and after its one block from a line `begin` to a line `end`."""
    text = open(path).read()
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"{path} needs one marked block: a line {begin!r}, then one {end!r}")
    head, rest = text.split(begin)
    return head, rest.split(end, 1)[1]


def replace_block(path, begin, end, block):
    """Replace the text between the lines `begin` and `end` in `path` (atomically)."""
    head, tail = text_around_block(path, begin, end)
    write_text(path, head + begin + "\n" + block + "\n" + end + tail)
