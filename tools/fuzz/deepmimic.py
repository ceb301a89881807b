"""Fuzz family ``deepmimic``: damaged DeepMimic clips (JSON ``{"Loop", "Frames"}``) read by
``gidrmbo motion info FILE [--fps F]``.

Seeds: the clips of the development data (``motions/deepmimic/*.txt`` under
:func:`scenes.assets.shared_data_dir`, where present) and a small clip made here. Every mutation
makes the clip (or the ``--fps`` asked of it) invalid for certain: a value that is not a finite
number (NaN, Infinity, 1e400, a 400-digit integer, a string, a boolean, null, a list), a frame with
a value missing or one too many, a frame nested in a list, a bad ``dt``, a quaternion of norm 0 or
50, ``Frames`` of the wrong type or length (also above the frame limit), a non-string ``Loop``, a cut
before the closing brace, a non-UTF-8 byte, JSON nested 2,000 to 200,000 deep, random bytes after
``{``, an ``--fps`` whose frame count passes the limit.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, mutate
from tools.fuzz._motion_capture import fps_past_limit, motion_info_cases

FAMILY = "deepmimic"
_QUATS = (4, 8, 12, 16, 21, 25, 30, 35, 39)  # first column of every quaternion (w x y z) of a frame


def synthetic_clip(rng: np.random.Generator, frames: int = 20) -> dict:
    """A small valid clip (30 Hz): the root walks forward, every joint turns a little."""
    rows = []
    for t in range(frames):
        row = [1 / 30, 0.04 * t, 0.85, 0.0]
        for c in range(4, 44):
            row.append(0.0)
        for c in _QUATS:
            q = np.array([1.0, *rng.uniform(-0.2, 0.2, 3)])
            row[c:c + 4] = list(q / np.linalg.norm(q))
        for c in (20, 29, 34, 43):  # knees and elbows: revolute angles (radians)
            row[c] = float(rng.uniform(-1.0, 0.0))
        rows.append(row)
    return {"Loop": "wrap", "Frames": rows}


def seeds(rng: np.random.Generator) -> list[tuple[str, dict]]:
    """(name, parsed clip) of the seeds: the shared DeepMimic clips where present, and a synthetic one."""
    from scenes.assets import shared_data_dir

    out = [("synthetic.txt", synthetic_clip(rng))]
    sd = shared_data_dir()
    if sd is not None:
        out += [(p.name, json.loads(p.read_text())) for p in sorted((sd / "motions" / "deepmimic").glob("*.txt"))]
    return out


_BAD_VALUES = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1" + "0" * 400, "2e6", "\"0.5\"", "true",
               "false", "null", "[]", "[0.5]", "{}"]
_MARK = "\"\\u0000MARK\\u0000\""


def _with_value(clip: dict, r: int, c: int, value_json: str) -> str:
    d = json.loads(json.dumps(clip))
    d["Frames"][r][c] = "\u0000MARK\u0000"
    return json.dumps(d).replace(_MARK, value_json, 1)


def mutation(rng: np.random.Generator, clip: dict) -> tuple[str, str | bytes, str | None, list[str]]:
    """(label, damaged JSON text or bytes, field the error must name or None, extra argv)."""
    rows = clip["Frames"]
    T = len(rows)
    r, c = int(rng.integers(T)), int(rng.integers(44))
    k = int(rng.integers(0, 14))
    d = json.loads(json.dumps(clip))
    if k == 0:
        v = str(rng.choice(_BAD_VALUES))
        return f"Frames[{r}][{c}] = {v[:12]}", _with_value(clip, r, c, v), "Frames", []
    if k == 1:
        d["Frames"][r].pop(c)
        return f"Frames[{r}] without column {c}", json.dumps(d), "Frames", []
    if k == 2:
        d["Frames"][r].insert(c, 0.5)
        return f"Frames[{r}] with 45 values", json.dumps(d), "Frames", []
    if k == 3:
        d["Frames"][r] = [d["Frames"][r]]
        return f"Frames[{r}] nested in a list", json.dumps(d), "Frames", []
    if k == 4:  # every frame's dt but the last one's counts
        r = int(rng.integers(max(T - 1, 1)))
        v = float(rng.choice([0.0, -1 / 30, 1e-6, 1.5, 1e6]))
        d["Frames"][r][0] = v
        if T == 1:
            d["Frames"].append(list(d["Frames"][0]))
        return f"Frames[{r}] dt = {v:g}", json.dumps(d), "dt", []
    if k == 5:
        q = int(rng.choice(_QUATS))
        v = float(rng.choice([0.0, 1e-3, 50.0]))
        d["Frames"][r][q:q + 4] = [v] * 4
        return f"Frames[{r}] quaternion at column {q} = {v:g} x 4", json.dumps(d), "quaternion", []
    if k == 6:
        v = str(rng.choice(["[]", "{}", "\"frames\"", "3", "null", "[[]]", "[1, 2]"]))
        return f"Frames = {v}", mutate.json_replace(json.dumps(clip), "Frames", v), "Frames", []
    if k == 7:
        from scenes.motion import MAX_FRAMES

        return f"Frames of {MAX_FRAMES + 1} rows", mutate.json_replace(
            json.dumps({"Loop": "none", "Frames": []}), "Frames", "[" + ",".join(["[0]"] * (MAX_FRAMES + 1)) + "]"), \
            "Frames", []
    if k == 8:
        v = str(rng.choice(["1", "null", "[\"wrap\"]", "{\"a\": 1}", "true"]))
        return f"Loop = {v}", mutate.json_replace(json.dumps(clip), "Loop", v), "Loop", []
    if k == 9:  # any strict prefix of an object is invalid JSON
        text = json.dumps(clip)
        n = int(rng.integers(1, text.rindex("}")))
        return f"cut to {n} characters", text[:n], None, []
    if k == 10:
        data = bytearray(json.dumps(clip).encode())
        p = int(rng.integers(len(data)))
        data[p] = 0xFF
        return f"byte {p} = 0xff", bytes(data), None, []
    if k == 11:
        depth = int(rng.integers(2000, 200_000))
        return f"Frames nested {depth} deep", mutate.json_replace(json.dumps(clip), "Frames",
                                                                 mutate.deep_json(depth, rng)), None, []
    if k == 12:
        data = mutate.garbage(rng)
        return f"{{ and {len(data)} random bytes", b"{" + data, None, []
    label, field, argv = fps_past_limit(rng, float(np.sum(np.asarray(rows)[:-1, 0])))
    return label, json.dumps(clip), field, argv


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    return motion_info_cases(rng, workdir, n, seeds(rng), mutation)
