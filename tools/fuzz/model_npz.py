"""Fuzz family ``model-npz``: damaged GIDRM model files (.npz: a JSON ``header`` and the arrays of
both sub-vector models) read by ``gidrmbo plot-latent MODEL --out PNG``."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, cases_dir, mutate

FAMILY = "model-npz"


def seed_file(workdir: Path) -> Path:
    """A valid model (GIDRM on the walk-loop scene, 5 iterations), made once per workdir."""
    path = Path(workdir) / "seed_model.npz"
    if not path.exists():
        from estimator.gidrm import GIDRM
        from scenes.presets import make_scene

        GIDRM(max_iter=5).fit(make_scene("walk-loop", frames=60, fps=30.0)).save(path)
    return path


def _header_mutation(rng, header: dict) -> tuple[str, str, str]:
    """(label, header JSON text, field) of one invalid header."""
    h = json.loads(json.dumps(header))
    k = int(rng.integers(0, 10))
    if k == 0:
        v = ["\"gidrmbo-motion\"", "null", "3"][int(rng.integers(3))]
        return f"format = {v}", mutate.json_replace(json.dumps(h), "format", v), "format"
    if k == 1:
        v = ["\"9.0\"", "null", "1"][int(rng.integers(3))]
        return f"layout_version = {v}", mutate.json_replace(json.dumps(h), "layout_version", v), "layout_version"
    if k == 2:
        v = ["2", "0", "\"1\"", "null"][int(rng.integers(4))]
        return f"format_version = {v}", mutate.json_replace(json.dumps(h), "format_version", v), "format_version"
    if k == 3:
        v = mutate.BAD_POSITIVE_NUMBERS[int(rng.integers(len(mutate.BAD_POSITIVE_NUMBERS)))]
        key = ["fps", "height_mm"][int(rng.integers(2))]
        return f"{key} = {v[:20]}", mutate.json_replace(json.dumps(h), key, v), key
    if k == 4:
        key = ["params", "sub", "training"][int(rng.integers(3))]
        v = ["[]", "1", "\"x\""][int(rng.integers(3))] if key != "training" else "{}"
        return f"{key} = {v}", mutate.json_replace(json.dumps(h), key, v), key
    if k == 5:
        h["params"]["no_such_option"] = 1
        return "params has an unknown key", json.dumps(h), "params"
    if k == 6:
        name = ["root", "pose"][int(rng.integers(2))]
        key = ["scale", "lever_mm"][int(rng.integers(2))]
        v = mutate.BAD_POSITIVE_NUMBERS[int(rng.integers(len(mutate.BAD_POSITIVE_NUMBERS)))]
        return f"sub.{name}.{key} = {v[:20]}", _set_sub(h, name, key, v), key
    if k == 7:
        name = ["root", "pose"][int(rng.integers(2))]
        part, key, v = [("gpdm", "kind", "\"dense\""), ("gpdm", "q", "99"), ("gpdm", "q", "2"),
                        ("backmap", "n_train", "5"), ("backmap", "width_", "-1"), ("gpdm", "q", "0")][int(rng.integers(6))]
        return f"sub.{name}.{part}.{key} = {v}", _set_sub(h, name, key, v, part), key if key != "q" or v in ("99", "0") else "gpdm"
    if k == 8:
        depth = int(rng.integers(1000, 100000))
        return f"header nested {depth} deep", mutate.deep_json(depth, rng), "header"
    return "header not JSON", json.dumps(h)[: int(rng.integers(1, 200))], "header"


def _set_sub(h: dict, name: str, key: str, value_json: str, part: str | None = None) -> str:
    """Header text with sub[name][part][key] (or sub[name][key]) replaced by raw JSON text."""
    marker = "\u0000MARK\u0000"
    target = h["sub"][name] if part is None else h["sub"][name][part]
    target[key] = marker
    return json.dumps(h).replace(json.dumps(marker), value_json)


def _array_mutation(rng, arrays: dict) -> tuple[str, dict, str]:
    """(label, arrays, field) with one invalid array."""
    arrays = dict(arrays)
    key = sorted(arrays)[int(rng.integers(len(arrays)))]
    a = arrays[key]
    k = int(rng.integers(0, 6))
    if k == 0 and a.dtype.kind == "f":
        b = a.copy()
        b.flat[int(rng.integers(b.size))] = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
        arrays[key] = b
        return f"{key}: non-finite entry", arrays, key
    if k == 1:
        shape = list(a.shape)
        ax = int(rng.integers(len(shape)))
        shape[ax] += int(rng.choice([-1, 1, 3])) if shape[ax] > 1 else 2
        arrays[key] = np.resize(a, tuple(shape))
        return f"{key}: shape {a.shape} -> {tuple(shape)}", arrays, key
    if k == 2:
        arrays[key] = a[None] if rng.random() < 0.5 else a.reshape(-1)[:1].reshape(())
        return f"{key}: ndim {a.ndim} -> {arrays[key].ndim}", arrays, key
    if k == 3:
        kind = ["str", "complex", "bool"][int(rng.integers(3))]
        arrays[key] = {"str": a.astype(str), "complex": a.astype(complex), "bool": a > 0}[kind]
        if kind == "bool" and a.dtype.kind in "iu":  # bool index arrays: make them floats (also wrong)
            arrays[key] = a.astype(np.float32) + 0.5
        return f"{key}: dtype {arrays[key].dtype}", arrays, key
    if k == 4:
        del arrays[key]
        return f"no array {key}", arrays, key
    extra = "pose.gpdm.extra"
    arrays[extra] = np.zeros(3)
    return f"extra array {extra}", arrays, extra


def _range_mutation(rng, arrays: dict) -> tuple[str, dict, str]:
    """(label, arrays, field) with values out of their range (negative weights, bad indices, lengths)."""
    arrays = dict(arrays)
    name = ["root", "pose"][int(rng.integers(2))]
    k = int(rng.integers(0, 3))
    if k == 0:
        key = f"{name}.gpdm." + ["beta", "alpha", "w"][int(rng.integers(3))]
        b = arrays[key].copy()
        b[int(rng.integers(len(b)))] = -abs(b[0]) if rng.random() < 0.5 else 0.0
        arrays[key] = b
        return f"{key}: a weight <= 0", arrays, key
    if k == 1:
        key = f"{name}.backmap.centre_index"
        b = arrays[key].copy()
        b[int(rng.integers(len(b)))] = int(rng.choice([-1, 10**6]))
        arrays[key] = b
        return f"{key}: index out of range", arrays, key
    key = f"{name}.gpdm.lengths"
    b = arrays[key].copy()
    b[0] += int(rng.choice([-1, 1, -b[0]]))
    arrays[key] = b
    return f"{key}: lengths do not sum to the frames", arrays, "lengths"


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    seed = seed_file(workdir)
    members = mutate.read_npz_members(seed)
    header = json.loads(str(members.pop("header")))
    for i in range(n):
        d = cases_dir(workdir, i)
        path, out = d / "model.npz", d / "latent.png"
        k = int(rng.integers(0, 7))
        field = None
        if k in (0, 1):
            label, field = mutate.damaged_npz(seed, path, ["header"] + sorted(members), k == 1, rng)
        elif k == 2:
            label, text, field = _header_mutation(rng, header)
            mutate.write_npz(path, {"header": text, **members})
        elif k == 3:
            label, arrays, field = _array_mutation(rng, members)
            mutate.write_npz(path, {"header": json.dumps(header), **arrays})
        elif k == 4:
            label, arrays, field = _range_mutation(rng, members)
            mutate.write_npz(path, {"header": json.dumps(header), **arrays})
        elif k == 5:
            field = sorted(members)[int(rng.integers(len(members)))]
            nrows = int(rng.choice([10**8, 2**40]))
            arrays = dict(members)
            arrays[field] = mutate.npy_bytes(descr="<f8", shape=(nrows,) + members[field].shape[1:],
                                             payload=members[field].tobytes())
            label = f"{field}: header claims {nrows} rows"
            mutate.write_npz(path, {"header": json.dumps(header), **arrays})
        else:
            data = mutate.garbage(rng)
            path.write_bytes(b"PK\x03\x04" + data if rng.random() < 0.5 else data)
            label = f"{len(data)} random bytes"
        yield Case(label, ["plot-latent", str(path), "--out", str(out)], path, out, field, d)
