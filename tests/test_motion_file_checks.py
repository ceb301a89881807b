"""Malformed BVH and DeepMimic files: one line naming the file, the field (the line for BVH) and the
expected form; the frame-count limit is checked before anything proportional to it is allocated."""
from __future__ import annotations

import json
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from scenes.bvh import parse_bvh
from scenes.deepmimic import DM_FRAME_WIDTH, load_deepmimic, read_deepmimic
from scenes.importers import load_motion
from scenes.motion import MAX_FRAMES

HIER = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation "
        "Xrotation Yrotation\n  JOINT Leg\n  {\n    OFFSET 0 -40 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "    End Site\n    {\n      OFFSET 0 -40 0\n    }\n  }\n}\n")  # 9 channels, MOTION on line 16, frame k on line 19 + k


def bvh_text(frames=None, header="Frames: 3\nFrame Time: 0.01\n"):
    rows = frames if frames is not None else ["0 90 0 1 2 3 4 5 6"] * 3
    return HIER + "MOTION\n" + header + "\n".join(rows) + "\n"


def dm_clip(T=4, dt=1 / 30):
    row = [dt, 0.0, 0.9, 0.0] + [1.0, 0.0, 0.0, 0.0] * 2 + [1.0, 0, 0, 0]
    joints = [[1.0, 0, 0, 0], [0.3], [1.0, 0, 0, 0], [1.0, 0, 0, 0], [0.2]] * 2
    row = row + [v for j in joints for v in j]
    assert len(row) == DM_FRAME_WIDTH
    return {"Loop": "none", "Frames": [list(row) for _ in range(T)]}


def write_dm(path, data):
    path.write_text(json.dumps(data))
    return path


def test_valid_tiny_files_load():
    b = parse_bvh(bvh_text(), "t.bvh")
    assert b.frames.shape == (3, 9) and b.names == ["Hips", "Leg", "Leg_end"] and b.ignored_frame_lines == 0


@pytest.mark.parametrize("rows,needle", [
    (["0 90 0 1 2 3 4 5 6", "0 90 0 1 2 3 4 5", "0 90 0 1 2 3 4 5 6"], r"t\.bvh: line 20: frame 1 has 8 numbers; expected 9"),
    (["0 90 0 1 2 3 4 5 6", "0 90 0 1 2 3 4 5 6 7", "0 90 0 1 2 3 4 5 6"], r"line 20: frame 1 has 10 numbers"),
    (["0 90 0 1 2 3 4 5 6"] * 2, r"MOTION has 2 frame lines; expected Frames \(3\) x channels \(9\)"),
    (["0 90 0 1 2 3 4 5 6", "0 90 nan 1 2 3 4 5 6", "0 90 0 1 2 3 4 5 6"], r"line 20: frame 1 channel 3 is nan"),
    (["0 90 0 1 2 3 4 5 6", "0 90 0 1 2 3 4 5 6", "0 90 0 1e300 2 3 4 5 6"], r"line 21: frame 2 channel 4 is 1e\+300"),
    (["0 90 0 1 2 3 4 5 6", "0 90 0 1 x 3 4 5 6", "0 90 0 1 2 3 4 5 6"], r"line 20: frame 1 channel 5 is 'x'; expected a number"),
])
def test_bvh_frame_lines_must_match_the_hierarchy(rows, needle):
    """A frame line with a channel missing used to shift every later channel ('speed 285 m/s')."""
    with pytest.raises(ValueError, match=needle) as e:
        parse_bvh(bvh_text(rows), "t.bvh")
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("header,needle", [
    (f"Frames: {MAX_FRAMES + 1}\nFrame Time: 0.01\n", r"line 17: 'Frames:' must be an integer 1\.\.1000000"),
    ("Frames: 0\nFrame Time: 0.01\n", r"line 17: 'Frames:' must be an integer"),
    ("Frames: 3\nFrame Time: 1e9\n", r"line 18: 'Frame Time:' must be 0\.0001 to 1 seconds, got '1e9'"),
    ("Frames: 3\nFrame Time: nan\n", r"'Frame Time:' must be"),
    ("Frames: 3\nFrame Time: 0\n", r"'Frame Time:' must be"),
    ("Frames: 3\nFrame Time: 0.01 0 90 0 1 2 3 4 5 6\n", r"line 18: frame data must start on the line after"),
    ("Frame: 3\n", r"MOTION must start with 'Frames: N'"),
])
def test_bvh_motion_header_limits(header, needle):
    with pytest.raises(ValueError, match=needle):
        parse_bvh(bvh_text(header=header), "t.bvh")


@pytest.mark.parametrize("old,new,needle", [
    ("CHANNELS 3 Zrotation", "CHANNELS 7 Zrotation", r"line 9: CHANNELS count must be an integer 0\.\.6, got '7'"),
    ("CHANNELS 3 Zrotation", "CHANNELS -1 Zrotation", r"CHANNELS count must be an integer 0\.\.6, got '-1'"),
    ("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 inf 0\n    CHANNELS", r"line 8: OFFSET of joint 'Leg' must be 3 finite"),
    ("JOINT Leg", "JOINT Hips", r"line 6: joint name 'Hips' also used at line 2"),
    ("JOINT Leg", "ROOT Leg", r"line 6: ROOT 'Leg' inside another joint"),
    ("  }\n}\n", "  }\n}\nROOT B\n{\n}\n", r"line 16: a second ROOT 'B'"),
])
def test_bvh_hierarchy_checks(old, new, needle):
    with pytest.raises(ValueError, match=needle):
        parse_bvh(bvh_text().replace(old, new, 1), "t.bvh")


def test_bvh_extra_complete_frame_lines_are_checked_then_reported(tmp_path):
    b = parse_bvh(bvh_text(["0 90 0 1 2 3 4 5 6"] * 4), "t.bvh")
    assert b.frames.shape == (3, 9) and b.ignored_frame_lines == 1
    with pytest.raises(ValueError, match="line 22: frame 3 has 2 numbers"):
        parse_bvh(bvh_text(["0 90 0 1 2 3 4 5 6"] * 3 + ["1 2"]), "t.bvh")


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d["Frames"][2].pop(), r"field 'Frames' must be \(T, 44\) numbers .*; frame 2 has 43 values"),
    (lambda d: d["Frames"][1].__setitem__(5, "1.0"), r"field 'Frames' frame 1 column 5 must be a number .* got str '1\.0'"),
    (lambda d: d["Frames"][1].__setitem__(5, True), r"field 'Frames' frame 1 column 5 must be a number .* got bool"),
    (lambda d: d["Frames"][1].__setitem__(5, None), r"field 'Frames' frame 1 column 5 must be a number .* got NoneType"),
    (lambda d: d["Frames"][1].__setitem__(5, [1.0]), r"field 'Frames' frame 1 column 5 must be a number .* got list"),
    (lambda d: d["Frames"][0].__setitem__(2, float("nan")), r"field 'Frames' frame 0 column 2 is nan; expected a finite number"),
    (lambda d: d["Frames"][3].__setitem__(3, float("inf")), r"field 'Frames' frame 3 column 3 is inf"),
    (lambda d: d["Frames"][0].__setitem__(0, 1e6), r"field 'Frames' frame 0 column 0 \(dt\) is 1e\+06 s; expected 0\.0001 to 1 seconds"),
    (lambda d: d["Frames"][1].__setitem__(0, 0.0), r"field 'Frames' frame 1 column 0 \(dt\) is 0 s"),
    (lambda d: d["Frames"][2].__setitem__(slice(21, 25), [0.0] * 4), r"field 'Frames' frame 2 columns 21\.\.24 \(r_ankle quaternion w x y z\) have norm 0"),
    (lambda d: d.__setitem__("Frames", {"a": 1}), r"field 'Frames' must be a list of 1 to 1000000 frames, got dict"),
    (lambda d: d.__setitem__("Frames", []), r"field 'Frames' must be a list of 1 to 1000000 frames, got 0 frames"),
    (lambda d: d.__setitem__("Loop", 3), r"field 'Loop' must be a string"),
    (lambda d: d.pop("Frames"), r"field 'Frames' missing"),
])
def test_deepmimic_fields_are_checked(tmp_path, mutate, needle):
    d = dm_clip()
    mutate(d)
    p = write_dm(tmp_path / "c.txt", d)
    with pytest.raises(ValueError, match=r"c\.txt: " + needle) as e:
        read_deepmimic(p)
    assert "\n" not in str(e.value)


def test_deepmimic_deep_nesting_and_damaged_bytes_are_one_line(tmp_path):
    p = tmp_path / "deep.txt"
    p.write_text('{"Loop": "wrap", "Frames": ' + "[" * 200_000 + "]" * 200_000 + "}")
    with pytest.raises(ValueError, match=r"deep\.txt: not valid JSON \(arrays or objects nested too deeply\)"):
        read_deepmimic(p)
    p.write_bytes(json.dumps(dm_clip()).encode()[:-40] + b"\xff\xfe")
    with pytest.raises(ValueError, match=r"deep\.txt: not a DeepMimic JSON clip text file \(byte \d+ is not UTF-8\)"):
        read_deepmimic(p)
    p.write_text(json.dumps(dm_clip())[:-30])
    with pytest.raises(ValueError, match=r"deep\.txt: not valid JSON \(.* at line 1\)"):
        read_deepmimic(p)


def test_huge_resampling_is_refused_before_allocating(tmp_path):
    """A small clip of 1 s frames (the longest allowed; a huge frame time is refused when read: it
    used to make `motion info --fps 30` allocate many GiB) resampled at 3,000 Hz would be 1,197,001
    frames: refused, with a peak of a few MB."""
    d = dm_clip(T=400, dt=1.0)  # 399 s
    p = write_dm(tmp_path / "slow.txt", d)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"slow\.txt: fps 3000 over 399 s gives 1197001 frames; at most 1000000"):
            load_deepmimic(p, fps=3000.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, peak
    m = load_deepmimic(write_dm(tmp_path / "ok.txt", dm_clip(T=5, dt=0.5)), fps=30.0)
    assert len(m) == 61 and np.isfinite(m.poses).all()


def test_cli_prints_one_line_and_exits_2(tmp_path):
    p = tmp_path / "gap.bvh"
    p.write_text(bvh_text(["0 90 0 1 2 3 4 5 6", "0 90 0 1 2 3 4 5", "0 90 0 1 2 3 4 5 6"]))
    r = subprocess.run([sys.executable, "-m", "tools.cli", "motion", "info", str(p), "--fps", "30"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and f"{p}: line 20: frame 1 has 8 numbers; expected 9" in r.stderr


def test_load_motion_names_unreadable_paths(tmp_path):
    with pytest.raises(ValueError, match="cannot read the motion file"):
        load_motion(tmp_path)


def test_files_over_the_size_limit_are_refused_unread(tmp_path):
    from scenes.source_take import MAX_FILE_BYTES

    p = tmp_path / "huge.bvh"
    with open(p, "wb") as f:  # sparse: nothing is written to disk
        f.write(b"HIERARCHY\n")
        f.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ValueError, match=rf"huge\.bvh: {MAX_FILE_BYTES + 1} bytes; a BVH file may have at most"):
        load_motion(p)


def test_gait_autocorrelation_is_the_direct_sum():
    """gait_stats' autocorrelation by FFT equals np.correlate's O(T^2) sum (which took minutes on a
    100,000-frame take)."""
    from scenes.plausibility import autocorrelation

    rng = np.random.default_rng(1)
    for T in (8, 9, 257, 1000):
        x = rng.normal(size=T)
        np.testing.assert_allclose(autocorrelation(x), np.correlate(x, x, "full")[T - 1:], rtol=0, atol=1e-10 * T)
