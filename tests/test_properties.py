"""Property-based tests (hypothesis) of the loaders: whatever the input, a loader returns valid
data or raises one ValueError line that names the file (never another exception)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from scenes import atomic
from scenes.cameras import MAX_DISTANCE_MM, humaneva3, load_cameras, save_cameras
from scenes.jsonio import MAX_DEPTH, _depth, parse_json
from scenes.motion import Motion

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _one_line(err: ValueError, path) -> None:
    text = str(err)
    assert "\n" not in text and str(path) in text


# --- pose arrays in motion npz files --------------------------------------------------------------
pose_arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.complex128, np.bool_, np.dtype("<U3")]),
    shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=42),
    elements=None)


@FAST
@given(poses=pose_arrays, fps=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10**6)))
def test_motion_npz_loads_valid_poses_or_names_the_field(tmp_path, poses, fps):
    p = tmp_path / "m.npz"
    from tools.fuzz import mutate

    mutate.write_npz(p, {"poses": poses, "header": json.dumps({"fps": fps})})
    try:
        m = Motion.load(p)
    except ValueError as e:
        _one_line(e, p)
        assert "'poses'" in str(e) or "'fps'" in str(e)
        return
    assert m.poses.dtype == np.float64 and m.poses.ndim == 2 and m.poses.shape[1] == 40 and len(m) >= 1
    assert np.isfinite(m.poses).all() and 1 <= m.fps <= 10000
    np.testing.assert_array_equal(m.poses, poses.astype(np.float64))


@FAST
@given(data=st.data())
def test_a_damaged_motion_npz_is_refused_or_reads_exactly_the_original(tmp_path, data):
    """Random byte edits anywhere in the file: the loader refuses in one line, or (edits in zip
    fields nothing depends on) returns exactly the saved motion."""
    p = tmp_path / "m.npz"
    ref = Motion(np.random.default_rng(0).normal(size=(6, 40)), 30.0, "S1", "test")
    ref.save(p)
    raw = bytearray(p.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    p.write_bytes(bytes(raw))
    try:
        m = Motion.load(p)
    except ValueError as e:
        _one_line(e, p)
        return
    np.testing.assert_array_equal(m.poses, ref.poses)
    assert (m.fps, m.subject, m.source) == (ref.fps, ref.subject, ref.source)


# --- camera JSON ---------------------------------------------------------------------------------
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                    st.sampled_from([10**400, -10**400, 1e308, -1e308]), st.text(max_size=3), st.none(), st.booleans())
matrices = st.one_of(st.lists(st.lists(numbers, min_size=3, max_size=3), min_size=3, max_size=3),
                     st.lists(numbers, max_size=9), numbers)


@FAST
@given(field=st.sampled_from(["width", "height", "K", "R", "t", "dist", "name"]), value=st.one_of(numbers, matrices),
       cam=st.integers(0, 2))
def test_camera_json_field_is_valid_or_refused_in_one_line(tmp_path, field, value, cam):
    p = tmp_path / "cams.json"
    save_cameras(humaneva3(64, 48), p)
    doc = json.loads(p.read_text())
    doc["cameras"][cam][field] = value
    p.write_text(json.dumps(doc))
    try:
        cams = load_cameras(p)
    except ValueError as e:
        _one_line(e, p)
        assert f"cameras[{cam}]" in str(e)
        return
    c = cams[cam]
    assert 0 < c.width <= 65536 and 0 < c.height <= 65536
    for a in (c.K, c.R, c.t, c.dist):
        assert np.isfinite(a).all()
    assert np.abs(c.t).max() <= MAX_DISTANCE_MM


json_values = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text(max_size=5)),
                           lambda kids: st.one_of(st.lists(kids, max_size=3),
                                                  st.dictionaries(st.text(max_size=3), kids, max_size=3)),
                           max_leaves=30)


@FAST
@given(value=json_values, depth=st.integers(0, 3 * MAX_DEPTH))
def test_parse_json_returns_or_raises_one_value_error(value, depth):
    text = "[" * depth + json.dumps(value) + "]" * depth
    try:
        got = parse_json(text, "x.json")
    except ValueError as e:
        assert str(e) == "x.json: not valid JSON (arrays or objects nested too deeply)" and _depth(text) > MAX_DEPTH
        return
    assert json.dumps(got) == text and _depth(text) <= MAX_DEPTH


# --- npz files in general (the header) -------------------------------------------------------------
@FAST
@given(header=st.one_of(json_values, st.text(max_size=40)))
def test_npz_header_is_an_object_or_refused(tmp_path, header):
    from tools.fuzz import mutate

    p = tmp_path / "h.npz"
    mutate.write_npz(p, {"header": header if isinstance(header, str) else json.dumps(header), "a": np.zeros(3)})
    try:
        h, arrays = atomic.load_npz(p, "test")
    except ValueError as e:
        _one_line(e, p)
        return
    assert isinstance(h, dict) and list(arrays) == ["a"]


# --- dataset folders -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    from scenes.cameras import humaneva3 as rig
    from tools import dataset as D

    out = tmp_path_factory.mktemp("prop") / "ds"
    rng = np.random.default_rng(0)
    w = D.DatasetWriter(out, n_frames=8, cameras=rig(16, 12), key="k", chunk=4,
                        metadata={"software_version": "t", "seed": 0, "subject": "S1", "fps": 30.0})
    for a, b in w.pending():
        n = b - a
        w.write_chunk(a, b, {"poses": rng.normal(size=(n, 40)), "markers3d": rng.normal(size=(n, 15, 3)),
                             "markers2d": rng.normal(size=(n, 3, 15, 2)), "silhouettes": rng.random((n, 3, 12, 16)) < .5})
    return w.commit()


@FAST
@given(key=st.sampled_from(["fps", "frames", "chunk_frames", "resolution", "format_version", "subject", "seed",
                            "layout_version", "format"]),
       value=st.one_of(numbers, st.lists(numbers, max_size=3)))
def test_dataset_metadata_is_valid_or_refused_in_one_line(small_dataset, tmp_path, key, value):
    from tools import dataset as D

    ds = tmp_path / "ds"
    shutil.rmtree(ds, ignore_errors=True)
    shutil.copytree(small_dataset, ds)
    meta = json.loads((ds / "metadata.json").read_text())
    meta[key] = value
    (ds / "metadata.json").write_text(json.dumps(meta))
    try:
        d = D.open_dataset(ds)
    except (ValueError, FileNotFoundError) as e:
        _one_line(e, ds)
        return
    assert d.n_frames == 8 and 1 <= d.fps <= 10000 and d.resolution == (16, 12)
    assert d.poses[:].shape == (8, 40)
