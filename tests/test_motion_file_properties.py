"""Property tests (hypothesis) of the BVH and DeepMimic readers: every valid generated file reads back
exactly; every malformed one is a one-line ValueError naming the file, never a traceback or a silent
accept (a mutation that leaves the file valid must read back as the original)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenes.bvh import parse_bvh
from scenes.deepmimic import DM_FRAME_WIDTH, read_deepmimic

SETTINGS = settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
AXES = ["Xrotation", "Yrotation", "Zrotation"]
POS = ["Xposition", "Yposition", "Zposition"]
small = st.floats(-500, 500, allow_nan=False, width=32)


@st.composite
def bvh_files(draw):
    """(text, frames (T, C)) of a valid chain skeleton with any channel order per joint."""
    J = draw(st.integers(1, 4))
    T = draw(st.integers(1, 5))
    chans = []
    text = "HIERARCHY\n"
    for j in range(J):
        ch = draw(st.permutations(AXES))
        if j == 0:
            ch = draw(st.permutations(POS)) + ch
        chans.append(ch)
        off = [draw(small) for _ in range(3)]
        text += f"{'ROOT' if j == 0 else 'JOINT'} J{j}\n{{\nOFFSET {off[0]!r} {off[1]!r} {off[2]!r}\n"
        text += f"CHANNELS {len(ch)} {' '.join(ch)}\n"
    text += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * J
    C = sum(len(c) for c in chans)
    vals = np.array(draw(st.lists(st.lists(small, min_size=C, max_size=C), min_size=T, max_size=T)))
    ft = draw(st.floats(1e-3, 1.0))
    text += f"MOTION\nFrames: {T}\nFrame Time: {ft!r}\n"
    text += "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in vals)
    return text, vals


def _one_line(e: ValueError, where: str) -> bool:
    return str(e).startswith(f"{where}: ") and "\n" not in str(e)


@SETTINGS
@given(bvh_files())
def test_valid_bvh_reads_back_exactly(f):
    text, vals = f
    b = parse_bvh(text, "gen.bvh")
    np.testing.assert_array_equal(b.frames, vals)


def _frame_lines(text):
    lines = text.split("\n")
    start = next(i for i, s in enumerate(lines) if s.startswith("Frame Time:")) + 1
    return lines, list(range(start, len(lines) - 1))


@SETTINGS
@given(bvh_files(), st.data())
def test_malformed_bvh_is_one_line_naming_the_file(f, data):
    text, vals = f
    lines, rows = _frame_lines(text)
    kind = data.draw(st.sampled_from(["drop", "add", "bad", "frames+", "time", "truncate", "channels"]))
    i = data.draw(st.sampled_from(rows))
    toks = lines[i].split()
    k = data.draw(st.integers(0, len(toks) - 1))
    if kind == "drop":  # a channel missing: every later channel would shift
        lines[i] = " ".join(toks[:k] + toks[k + 1:])
    elif kind == "add":
        lines[i] = " ".join(toks[:k] + ["1.5"] + toks[k:])
    elif kind == "bad":
        toks[k] = data.draw(st.sampled_from(["nan", "inf", "-inf", "1e300", "x", "1,5", "--1"]))
        lines[i] = " ".join(toks)
    elif kind == "frames+":
        j = next(n for n, s in enumerate(lines) if s.startswith("Frames:"))
        lines[j] = f"Frames: {len(rows) + data.draw(st.integers(1, 10**9))}"
    elif kind == "time":
        j = next(n for n, s in enumerate(lines) if s.startswith("Frame Time:"))
        lines[j] = "Frame Time: " + data.draw(st.sampled_from(["0", "-0.01", "nan", "1e9", "abc", ""]))
    elif kind == "channels":
        j = next(n for n, s in enumerate(lines) if s.startswith("CHANNELS"))
        n = int(lines[j].split()[1])
        lines[j] = lines[j].replace(f"CHANNELS {n}", f"CHANNELS {data.draw(st.sampled_from([n - 1, n + 1, 7, -1]))}", 1)
    bad = "\n".join(lines)
    if kind == "truncate":
        bad = text[:data.draw(st.integers(0, len(text) - 1))]
    try:
        b = parse_bvh(bad, "gen.bvh")
    except ValueError as e:
        assert _one_line(e, "gen.bvh"), str(e)
        return
    # accepted: only a truncation inside the last line's trailing whitespace, or one that cut the last
    # number short (still a number: then it must be that shorter number, nothing else moved)
    assert kind == "truncate", (kind, bad[-200:])
    assert b.frames.shape == vals.shape
    np.testing.assert_array_equal(b.frames[:-1], vals[:-1])
    last = bad.rstrip().split("\n")[-1].split()
    np.testing.assert_array_equal(b.frames[-1], np.array(last, dtype=float))


def _quat(draw):
    q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    n = np.linalg.norm(q)
    return list(q / n) if n > 0.2 else [1.0, 0.0, 0.0, 0.0]


@st.composite
def dm_clips(draw):
    T = draw(st.integers(1, 5))
    frames = []
    for _ in range(T):
        row = [draw(st.floats(1e-3, 0.1)), draw(small) / 100, draw(small) / 100, draw(small) / 100]
        row += _quat(draw) + _quat(draw) + _quat(draw)
        for w in (4, 1, 4, 4, 1) * 2:
            row += _quat(draw) if w == 4 else [draw(st.floats(-3, 3))]
        frames.append(row)
    assert len(frames[0]) == DM_FRAME_WIDTH
    return {"Loop": draw(st.sampled_from(["wrap", "none"])), "Frames": frames}


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("dm")


@SETTINGS
@given(dm_clips())
def test_valid_deepmimic_reads_back(clip_dir, d):
    p = clip_dir / "ok.txt"
    p.write_text(json.dumps(d))
    take = read_deepmimic(p)
    F = np.array(d["Frames"])
    assert len(take.times) == len(F) and np.allclose(take.times[1:], np.cumsum(F[:-1, 0]))
    assert np.allclose(take.root_pos[:, 2], F[:, 2] * 1000.0)  # DeepMimic y up = project z
    assert np.isfinite(take.local).all()


@SETTINGS
@given(dm_clips(), st.data())
def test_malformed_deepmimic_is_one_line_naming_the_file(clip_dir, d, data):
    rows = d["Frames"]
    r = data.draw(st.integers(0, len(rows) - 1))
    c = data.draw(st.integers(0, DM_FRAME_WIDTH - 1))
    kind = data.draw(st.sampled_from(["value", "drop", "add", "nest", "dt", "quat", "frames", "loop", "truncate"]))
    if kind == "value":
        rows[r][c] = data.draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e300, "1.0", True, None, [1.0], {}]))
    elif kind == "drop":
        rows[r].pop(c)
    elif kind == "add":
        rows[r].insert(c, 0.5)
    elif kind == "nest":
        rows[r] = [rows[r]]
    elif kind == "dt":
        r = data.draw(st.integers(0, max(len(rows) - 2, 0)))
        rows[r][0] = data.draw(st.sampled_from([0.0, -0.1, 1e6, 1.5]))
        if len(rows) == 1:  # the last frame's dt is not used: give the clip a second frame
            rows.append(list(rows[0]))
    elif kind == "quat":
        c0 = data.draw(st.sampled_from([4, 8, 12, 16, 21, 25, 30, 35, 39]))
        rows[r][c0:c0 + 4] = [data.draw(st.sampled_from([0.0, 1e-3, 50.0]))] * 4
    elif kind == "frames":
        d["Frames"] = data.draw(st.sampled_from([[], {}, "frames", 3, None, [[]], [[[1.0] * 44]]]))
    elif kind == "loop":
        d["Loop"] = data.draw(st.sampled_from([1, None, ["wrap"], {"a": 1}]))
    text = json.dumps(d)
    if kind == "truncate":
        text = text[:data.draw(st.integers(0, len(text) - 2))]
    p = clip_dir / "bad.txt"
    p.write_text(text)
    with pytest.raises(ValueError) as e:
        read_deepmimic(p)
    assert _one_line(e.value, str(p)), str(e.value)
