"""Fuzz family ``camera-json``: damaged camera files (scenes.cameras JSON) read by
``gidrmbo generate --cameras FILE`` (2 frames at 32x24 px, if it were accepted)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, cases_dir, mutate

FAMILY = "camera-json"

_BAD_SIDES = ["0", "-1", "1.5", "1" + "0" * 400, "1e400", "\"640\"", "null", "true", "70000", "[640]", "NaN"]
_HUGE = ["1e308", "-1e308", "1" + "0" * 400, "1e400", "NaN", "Infinity"]


def _matrix(rng, name: str, M: list) -> tuple[str, str]:
    """(label, JSON text) of an invalid K or R."""
    M = [list(map(float, r)) for r in M]
    k = int(rng.integers(0, 6))
    if k == 0:
        return f"{name} of shape 3x2", json.dumps([r[:2] for r in M])
    if k == 1:
        return f"{name} as text", json.dumps(str(M))
    if k == 2:
        i, j = int(rng.integers(3)), int(rng.integers(3))
        v = _HUGE[int(rng.integers(len(_HUGE)))]
        cells = [[json.dumps(c) for c in r] for r in M]
        cells[i][j] = v
        return f"{name}[{i}][{j}] = {v[:12]}", "[" + ", ".join("[" + ", ".join(r) + "]" for r in cells) + "]"
    if name == "K":
        M2 = [r[:] for r in M]
        which = int(rng.integers(3))
        if which == 0:
            M2[0][0] = -abs(M2[0][0]) if rng.random() < 0.5 else 0.0
        elif which == 1:
            M2[2][2] = 2.0
        else:
            M2[1][0] = 5.0
        return f"K broken ({['fx <= 0', 'K[2][2] != 1', 'not upper triangular'][which]})", json.dumps(M2)
    R = np.array(M)
    if k == 3:
        return "R scaled by 2", json.dumps((R * 2).tolist())
    if k == 4:
        return "R with det -1", json.dumps((R * np.array([[1], [1], [-1]])).tolist())
    return "R + 0.1 (not orthonormal)", json.dumps((R + 0.1).tolist())


def _camera_mutation(rng, cam: dict) -> tuple[str, dict | None, str, str | None]:
    """(label, camera with a marker, field, raw JSON for the marker) for one invalid camera."""
    cam = dict(cam)
    key = ["width", "height", "K", "R", "t", "dist", "name", "missing"][int(rng.integers(8))]
    if key in ("width", "height"):
        v = _BAD_SIDES[int(rng.integers(len(_BAD_SIDES)))]
        return f"{key} = {v[:12]}", cam, key, v
    if key in ("K", "R"):
        label, text = _matrix(rng, key, cam[key])
        return label, cam, key, text
    if key == "t":
        k = int(rng.integers(3))
        if k == 0:
            i = int(rng.integers(3))
            cells = [json.dumps(float(c)) for c in cam["t"]]
            cells[i] = _HUGE[int(rng.integers(len(_HUGE)))]
            return f"t[{i}] = {cells[i][:12]}", cam, "t", "[" + ", ".join(cells) + "]"
        if k == 1:
            return "t of 2 entries", cam, "t", json.dumps(cam["t"][:2])
        return "t as text", cam, "t", "\"0 0 4500\""
    if key == "dist":
        v = [json.dumps([0.0] * 20), "[NaN]", "\"none\"", "[1e9]", "[[1, 2], [3]]"][int(rng.integers(5))]
        return f"dist = {v[:16]}", cam, "dist", v
    if key == "name":
        v = ["{}", "[1]", "3", "\"" + "x" * 300 + "\""][int(rng.integers(4))]
        return f"name = {v[:12]}", cam, "name", v
    gone = ["width", "height", "K", "R", "t"][int(rng.integers(5))]
    del cam[gone]
    return f"no field {gone}", cam, gone, None


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    from scenes.cameras import cameras_to_json, humaneva3

    seed_text = cameras_to_json(humaneva3(160, 120)).strip()
    doc = json.loads(seed_text)
    for i in range(n):
        d = cases_dir(workdir, i)
        path, out = d / "cameras.json", d / "out"
        k = int(rng.integers(0, 5))
        field = None
        if k == 0:
            cut = int(rng.integers(0, len(seed_text)))
            path.write_text(seed_text[:cut])
            label = f"truncated to {cut} characters"
        elif k in (1, 2):  # the common case: one field of one camera
            c = int(rng.integers(len(doc["cameras"])))
            label, cam, field, raw = _camera_mutation(rng, doc["cameras"][c])
            marker = "\u0000MARK\u0000"
            if raw is not None:
                cam[field] = marker
            new = dict(doc, cameras=[cam if j == c else x for j, x in enumerate(doc["cameras"])])
            text = json.dumps(new)
            path.write_text(text.replace(json.dumps(marker), raw) if raw is not None else text)
            label = f"cameras[{c}]: {label}"
        elif k == 3:
            which = int(rng.integers(5))
            field = "cameras"
            if which == 0:
                text, label = json.dumps(dict(doc, cameras=[])), "no cameras"
            elif which == 1:
                text, label = json.dumps(dict(doc, cameras=doc["cameras"] * 22)), "66 cameras"
            elif which == 2:
                text, label = json.dumps(dict(doc, cameras={"C1": doc["cameras"][0]})), "cameras is an object"
            elif which == 3:
                text, label = ["3", "\"cams\"", "null", "[]"][int(rng.integers(4))], "top level not an object"
            else:
                text, label = json.dumps(dict(doc, cameras=[1, "a", None])), "cameras are not objects"
            path.write_text(text)
        else:
            which = int(rng.integers(3))
            if which == 0:
                depth = int(rng.integers(100, 100000))
                path.write_text(mutate.deep_json(depth, rng))
                label = f"nested {depth} deep"
            elif which == 1:
                path.write_bytes(b"{\"cameras\": [\"" + bytes([0xff, 0xfe, 0xc3]) + b"\"]}")
                label = "not UTF-8"
            else:
                path.write_bytes(mutate.garbage(rng))
                label = "random bytes"
        argv = ["generate", "--scene", "walk-loop", "--frames", "2", "--resolution", "32x24", "--cameras", str(path),
                "--out", str(out), "--quiet"]
        yield Case(label, argv, path, out, field, d)
