"""Fuzz family ``motion-npz``: damaged gidrmbo motion files (.npz: ``poses`` (T, 40) and a JSON
``header``) read by ``gidrmbo motion info FILE [--fps 30]``."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, cases_dir, mutate

FAMILY = "motion-npz"


def seed_file(workdir: Path) -> Path:
    """A valid motion npz (40 frames of the walk-loop scene at 30 Hz), made once per workdir."""
    path = Path(workdir) / "seed_motion.npz"
    if not path.exists():
        from scenes.presets import make_scene

        make_scene("walk-loop", frames=40, fps=30.0).save(path)
    return path


def _header_mutation(rng, header: str) -> tuple[str, str, str]:
    """(label, new header text, field) for one invalid header."""
    k = int(rng.integers(0, 7))
    if k == 0:
        return "header: not JSON", header[: int(rng.integers(0, len(header)))] + "}{", "header"
    if k == 1:
        v = mutate.BAD_OBJECTS[int(rng.integers(len(mutate.BAD_OBJECTS)))]
        return f"header = {v}", v, "header"
    if k == 2:
        d = json.loads(header)
        del d["fps"]
        return "header: no fps", json.dumps(d), "fps"
    if k == 3:
        v = (mutate.BAD_POSITIVE_NUMBERS + ["1e-300", "1e9"])[int(rng.integers(len(mutate.BAD_POSITIVE_NUMBERS) + 2))]
        return f"header.fps = {v[:20]}", mutate.json_replace(header, "fps", v), "fps"
    if k == 4:
        v = ["\"99.0\"", "\"0.1\"", "5", "null", "[]"][int(rng.integers(5))]
        return f"header.layout_version = {v}", mutate.json_replace(header, "layout_version", v), "layout_version"
    if k == 5:
        depth = int(rng.integers(2000, 200000))
        return f"header nested {depth} deep", mutate.deep_json(depth, rng), "header"
    field = ["subject", "meta"][int(rng.integers(2))]
    v = ["[]", "1", "null", "{\"a\": 1}"][int(rng.integers(4))] if field == "subject" else "[1, 2]"
    return f"header.{field} = {v}", mutate.json_replace(header, field, v), field


def _poses_mutation(rng, poses: np.ndarray):
    """(label, poses member: array or raw .npy bytes) for one invalid poses array."""
    k = int(rng.integers(0, 6))
    P = poses.copy()
    if k == 0:
        r, c = int(rng.integers(len(P))), int(rng.integers(P.shape[1]))
        v = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
        P[r, c] = v
        return f"poses[{r}, {c}] = {v}", P
    if k == 1:
        cols = int(rng.choice([c for c in range(1, 81) if c != 40]))
        return f"poses with {cols} columns", np.resize(P, (len(P), cols))
    if k == 2:
        shape = [(0, 40), (7,), (len(P), 40, 2), (), (len(P), 0)][int(rng.integers(5))]
        return f"poses of shape {shape}", np.resize(P, shape) if np.prod(shape) else np.zeros(shape)
    if k == 3:
        kind = ["complex", "str", "bool", "object"][int(rng.integers(4))]
        arr = {"complex": P.astype(complex) + 1j, "str": P.astype(str), "bool": P > 0,
               "object": P.astype(object)}[kind]
        return f"poses of dtype {kind}", arr
    if k == 4:
        n = int(rng.choice([10**7, 10**9, 2**40, 2**62]))
        return f"poses header claims ({n}, 40)", mutate.npy_bytes(descr="<f8", shape=(n, 40),
                                                                 payload=P.tobytes()[:4096])
    n = len(P)
    return "poses data shorter than its header", mutate.npy_bytes(descr="<f8", shape=(n, 40),
                                                                 payload=P.tobytes()[: int(rng.integers(0, n * 320))])


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    seed = seed_file(workdir)
    members = mutate.read_npz_members(seed)
    poses, header = members["poses"], str(members["header"])
    for i in range(n):
        d = cases_dir(workdir, i)
        path = d / "motion.npz"
        k = int(rng.integers(0, 6))
        field = None
        if k in (0, 1):
            label, field = mutate.damaged_npz(seed, path, ["poses", "header"], k == 1, rng)
        elif k == 2:
            label, text, field = _header_mutation(rng, header)
            mutate.write_npz(path, {"poses": poses, "header": text})
        elif k == 3:
            label, arr = _poses_mutation(rng, poses)
            field = "poses"
            mutate.write_npz(path, {"poses": arr, "header": header})
        elif k == 4:
            field = ["poses", "header"][int(rng.integers(2))]
            label = f"no {field} array"
            mutate.write_npz(path, {k2: v for k2, v in {"poses": poses, "header": header}.items() if k2 != field})
        else:
            data = mutate.garbage(rng)
            path.write_bytes(b"PK" + data if rng.random() < 0.5 else data)
            label = f"{len(data)} random bytes"
        argv = ["motion", "info", str(path)] + (["--fps", "30"] if rng.random() < 0.5 else [])
        yield Case(label, argv, path, None, field, d)
