"""Fuzz family ``bvh``: damaged BVH takes read by ``gidrmbo motion info FILE [--fps F]``.

Seeds: the CMU takes of the development data (``motions/cmu/*.bvh`` under
:func:`scenes.assets.shared_data_dir`, where present) and a small Biovision-style take made here.
Every mutation makes the file (or the ``--fps`` asked of it) invalid for certain: a frame line with
a number missing or one too many, a non-number / non-finite / huge value, ``Frames:`` above the
lines present or the limit, a bad ``Frame Time:``, a wrong ``CHANNELS`` count or name, a cut before
the last number, a non-UTF-8 byte, a repeated joint name, more joints than the limit, random bytes,
an ``--fps`` whose frame count passes the limit.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, mutate
from tools.fuzz._motion_capture import fps_past_limit, motion_info_cases

FAMILY = "bvh"

_BIOVISION = [  # name, parent, offset (cm, Y up, left = +x)
    ("Hips", None, (0, 0, 0)), ("Ab", "Hips", (0, 8, 0)), ("Chest", "Ab", (0, 20, 0)),
    ("Neck", "Chest", (0, 25, 0)), ("Head", "Neck", (0, 10, 0)),
    ("LeftCollar", "Chest", (4, 20, 0)), ("LeftShoulder", "LeftCollar", (14, 0, 0)),
    ("LeftElbow", "LeftShoulder", (0, -28, 0)), ("LeftWrist", "LeftElbow", (0, -26, 0)),
    ("RightCollar", "Chest", (-4, 20, 0)), ("RightShoulder", "RightCollar", (-14, 0, 0)),
    ("RightElbow", "RightShoulder", (0, -28, 0)), ("RightWrist", "RightElbow", (0, -26, 0)),
    ("LeftHip", "Hips", (9, -4, 0)), ("LeftKnee", "LeftHip", (0, -42, 0)), ("LeftAnkle", "LeftKnee", (0, -41, 0)),
    ("RightHip", "Hips", (-9, -4, 0)), ("RightKnee", "RightHip", (0, -42, 0)),
    ("RightAnkle", "RightKnee", (0, -41, 0)),
]
_END = {"Head": (0, 10, 0), "LeftWrist": (0, -8, 0), "RightWrist": (0, -8, 0), "LeftAnkle": (0, -5, 12),
        "RightAnkle": (0, -5, 12)}


def synthetic_take(rng: np.random.Generator, frames: int = 24) -> str:
    """A small valid Biovision-style BVH take (cm, 100 Hz): a slow walk forward with random joint
    rotations of up to 20 degrees."""
    kids = {n: [c for c, p, _ in _BIOVISION if p == n] for n, _, _ in _BIOVISION}
    off = {n: o for n, _, o in _BIOVISION}

    def write(n: str, depth: int) -> str:
        pad = "  " * depth
        ch = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if depth == 0 else \
            "3 Zrotation Xrotation Yrotation"
        s = (f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {n}\n{pad}{{\n{pad}  OFFSET {off[n][0]} {off[n][1]} "
             f"{off[n][2]}\n{pad}  CHANNELS {ch}\n")
        for c in kids[n]:
            s += write(c, depth + 1)
        if n in _END:
            e = _END[n]
            s += f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {e[0]} {e[1]} {e[2]}\n{pad}  }}\n"
        return s + f"{pad}}}\n"

    vals = rng.uniform(-20.0, 20.0, size=(frames, 6 + 3 * (len(_BIOVISION) - 1)))
    vals[:, 0:3] = [0.0, 95.0, 0.0] + np.outer(np.arange(frames), [0.0, 0.0, 1.2])
    rows = "\n".join(" ".join(f"{v:.4f}" for v in r) for r in vals)
    return "HIERARCHY\n" + write("Hips", 0) + f"MOTION\nFrames: {frames}\nFrame Time: 0.01\n{rows}\n"


def seeds(rng: np.random.Generator) -> list[tuple[str, str]]:
    """(name, text) of the seed takes: the shared CMU takes where present, and a synthetic one."""
    from scenes.assets import shared_data_dir

    out = [("synthetic.bvh", synthetic_take(rng))]
    sd = shared_data_dir()
    if sd is not None:
        out += [(p.name, p.read_text()) for p in sorted((sd / "motions" / "cmu").glob("*.bvh"))]
    return out


def _motion_rows(lines: list[str]) -> tuple[int, list[int]]:
    """Index of the 'Frame Time:' line and of every non-empty frame line after it."""
    ft = next(i for i, s in enumerate(lines) if s.strip().lower().startswith("frame time:"))
    return ft, [i for i in range(ft + 1, len(lines)) if lines[i].strip()]


def mutation(rng: np.random.Generator, text: str) -> tuple[str, str | bytes, str | None, list[str]]:
    """(label, damaged text or bytes, field the error must name or None, extra argv) for one seed."""
    lines = text.split("\n")
    ft, rows = _motion_rows(lines)
    k = int(rng.integers(0, 14))
    i = int(rng.choice(rows))
    toks = lines[i].split()
    c = int(rng.integers(len(toks)))
    frame = rows.index(i)
    if k == 0:  # the issue's case: one channel missing shifts every later channel
        lines[i] = " ".join(toks[:c] + toks[c + 1:])
        return f"frame {frame}: channel {c + 1} dropped", "\n".join(lines), "line", []
    if k == 1:
        lines[i] = " ".join(toks[:c] + [toks[c]] + toks[c:])
        return f"frame {frame}: channel {c + 1} doubled", "\n".join(lines), "line", []
    if k == 2:
        v = str(rng.choice(["nan", "NaN", "inf", "-inf", "Infinity", "1e300", "-2e6", "x", "1,5", "--1", "0x10",
                            "1e", "."]))
        toks[c] = v
        lines[i] = " ".join(toks)
        return f"frame {frame}: channel {c + 1} = {v}", "\n".join(lines), "line", []
    if k == 3:
        j = ft - 1
        n = len(rows) + int(rng.choice([1, 2, 10, 10**6, 10**12]))
        lines[j] = f"Frames: {n}"
        return f"Frames: {n} (of {len(rows)} lines)", "\n".join(lines), "Frames", []
    if k == 4:
        v = str(rng.choice(["0", "-0.01", "nan", "inf", "1e9", "11", "abc", "1e-7", ""]))
        lines[ft] = f"Frame Time: {v}"
        return f"Frame Time: {v or '(none)'}", "\n".join(lines), "line", []
    if k == 5:
        cl = [n for n, s in enumerate(lines) if s.strip().upper().startswith("CHANNELS")]
        j = int(rng.choice(cl))
        n = int(lines[j].split()[1])
        v = str(rng.choice([n - 1, n + 1, 7, -1, "x", "3.0"]))
        lines[j] = lines[j].replace(f"CHANNELS {n}", f"CHANNELS {v}", 1)
        return f"CHANNELS {n} -> {v} at line {j + 1}", "\n".join(lines), "line", []
    if k == 6:
        cl = [n for n, s in enumerate(lines) if "rotation" in s and s.strip().upper().startswith("CHANNELS")]
        j = int(rng.choice(cl))
        bad = str(rng.choice(["Wrotation", "Xrot", "rotation", "Xscale", "X-rotation"]))
        lines[j] = lines[j].replace("Zrotation", bad, 1).replace("Xrotation", bad, 1)
        return f"channel name {bad} at line {j + 1}", "\n".join(lines), "channel", []
    if k == 7:  # cut before the start of the last number: a frame line or more is missing or short
        last = text.rstrip()
        limit = max(last.rfind(" "), last.rfind("\t"), last.rfind("\n"))
        n = int(rng.integers(0, limit))
        return f"cut to {n} characters", text[:n], None, []
    if k == 8:
        data = bytearray(text.encode())
        p = int(rng.integers(len(data)))
        data[p] = 0xFF  # never valid UTF-8
        return f"byte {p} = 0xff", bytes(data), None, []
    if k == 9:  # any character of the frame data replaced by a letter
        start = sum(len(s) + 1 for s in lines[:ft + 1])
        p = int(rng.integers(start, len(text.rstrip())))
        return f"character {p} of the frame data = 'q'", text[:p] + "q" + text[p + 1:], "line", []
    if k == 10:
        names = [n for n, s in enumerate(lines) if s.strip().upper().startswith("JOINT")]
        a, b = (int(x) for x in rng.choice(names, size=2, replace=False))
        lines[b] = lines[b].split("JOINT")[0] + "JOINT " + lines[a].split()[1]
        return f"joint name of line {a + 1} repeated at line {b + 1}", "\n".join(lines), "line", []
    if k == 11:  # a chain of more joints than the limit
        depth = int(rng.integers(1001, 5000))
        chain = "".join(f"JOINT j{d}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for d in range(depth))
        head = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        return f"{depth + 1} nested joints", head + chain + "}\n" * (depth + 1) + "MOTION\nFrames: 1\nFrame Time: 0.01\n", \
            "joints", []
    if k == 12:
        data = mutate.garbage(rng)
        return f"{len(data)} random bytes", (b"HIERARCHY\n" + data if rng.random() < 0.5 else data), None, []
    label, field, argv = fps_past_limit(rng, (len(rows) - 1) * float(lines[ft].split(":")[1]))
    return label, text, field, argv


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    return motion_info_cases(rng, workdir, n, seeds(rng), mutation)
