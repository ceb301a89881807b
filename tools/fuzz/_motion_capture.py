"""What the ``bvh`` and ``deepmimic`` fuzz families share: one case per mutated seed, read by
``gidrmbo motion info FILE [--fps F]``, and an ``--fps`` whose frame count passes the limit."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from tools.fuzz import Case, cases_dir


def fps_past_limit(rng: np.random.Generator, duration_s: float) -> tuple[str, str, list[str]]:
    """(label, field, argv) of an ``--fps`` that makes 1.05 to 100 times the frame limit of a take of
    ``duration_s`` seconds (the resampled take would be allocated before anything else)."""
    from scenes.motion import MAX_FRAMES

    fps = float(rng.uniform(1.05, 100.0)) * MAX_FRAMES / max(duration_s, 1e-3)
    return f"--fps {fps:.6g} over {duration_s:.3g} s", "fps", ["--fps", f"{fps:.6g}"]


def motion_info_cases(rng: np.random.Generator, workdir: Path, n: int, pool: list, mutation: Callable
                      ) -> Iterator[Case]:
    """``n`` cases, each a seed of ``pool`` ((file name, seed) pairs) damaged by ``mutation(rng, seed)
    -> (label, text or bytes, field or None, extra argv)`` in its own directory; half of those without
    extra arguments also resample (``--fps 30``)."""
    for i in range(n):
        name, seed = pool[int(rng.integers(len(pool)))]
        label, data, field, extra = mutation(rng, seed)
        d = cases_dir(workdir, i)
        path = d / name
        if isinstance(data, bytes):
            path.write_bytes(data)
        else:
            path.write_text(data)
        fps = extra or (["--fps", "30"] if rng.random() < 0.5 else [])
        yield Case(f"{name}: {label}", ["motion", "info", str(path)] + fps, path, None, field, d)
