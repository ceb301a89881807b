"""Dataset format without GL: synthetic arrays through the writer, lazy/eager readers, resume, errors."""
import json

import numpy as np
import pytest
import zarr

from scenes.cameras import humaneva3
from tools import dataset as D

T, W, H = 21, 32, 24


def _arrays(rng, a, b, C=3, depth=True, parts=True):
    n = b - a
    out = {"poses": rng.normal(size=(n, 40)), "markers3d": rng.normal(size=(n, 15, 3)) * 1000,
           "markers2d": rng.uniform(0, W, size=(n, C, 15, 2)), "silhouettes": rng.random((n, C, H, W)) < 0.3}
    if depth:
        out["depth"] = rng.uniform(0, 5000, size=(n, C, H, W)).astype(np.float32)
    if parts:
        out["parts"] = rng.integers(0, 16, size=(n, C, H, W)).astype(np.uint8)
    return out


META = {"software_version": "test", "seed": 3, "subject": "S1", "fps": 60.0, "command_line": "test"}


def _writer(out, key="k1", **kw):
    return D.DatasetWriter(out, n_frames=T, cameras=humaneva3(W, H), metadata=META, key=key, depth=True,
                           parts=True, chunk=8, **kw)


def _write_all(out, seed=0):
    rng = np.random.default_rng(seed)
    w = _writer(out)
    full = {}
    for a, b in w.pending():
        arr = _arrays(rng, a, b)
        w.write_chunk(a, b, arr)
        for k, v in arr.items():
            full.setdefault(k, []).append(v)
    w.commit()
    return {k: np.concatenate(v) for k, v in full.items()}


def test_round_trip_bit_for_bit_lazy_and_eager(tmp_path):
    out = tmp_path / "ds"
    ref = _write_all(out)
    assert not D.partial_path(out).exists() and not (out / "progress.json").exists()
    lazy = D.open_dataset(out)
    assert isinstance(lazy.silhouettes, D.CheckedArray)  # not loaded
    assert lazy.n_frames == T and lazy.resolution == (W, H) and lazy.fps == 60.0 and lazy.subject == "S1"
    for name, arr in lazy.arrays.items():
        assert arr.chunks[0] == 8 and tuple(arr.chunks[1:]) == arr.shape[1:]  # chunked by frame ranges
    np.testing.assert_array_equal(lazy.silhouettes[5:13], ref["silhouettes"][5:13])
    ds = D.load_dataset(out)
    for k, v in ref.items():
        got = ds.arrays[k]
        assert got.dtype == v.dtype and got.shape == v.shape
        np.testing.assert_array_equal(got, v)
    cams = humaneva3(W, H)
    for a, b in zip(ds.cameras, cams):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
    assert ds.metadata["seed"] == 3 and ds.metadata["format"] == D.FORMAT
    assert ds.metadata["layout_version"] and ds.metadata["chunk_frames"] == 8
    assert ds.motion().poses.shape == (T, 40)


def test_masks_are_compressed(tmp_path):
    out = tmp_path / "ds"
    w = D.DatasetWriter(out, n_frames=16, cameras=humaneva3(160, 120), metadata=META, key="k", chunk=16)
    sil = np.zeros((16, 3, 120, 160), bool)
    sil[:, :, 30:90, 60:100] = True
    w.write_chunk(0, 16, {"poses": np.zeros((16, 40)), "markers3d": np.zeros((16, 15, 3)),
                          "markers2d": np.zeros((16, 3, 15, 2)), "silhouettes": sil})
    w.commit()
    stored = sum(p.stat().st_size for p in (out / "data.zarr" / "silhouettes").rglob("*") if p.is_file())
    assert stored < sil.size / 50


def test_resume_skips_finished_chunks_and_restarts_on_new_parameters(tmp_path):
    out = tmp_path / "ds"
    rng = np.random.default_rng(1)
    w = _writer(out)
    first = w.pending()[0]
    arr = _arrays(rng, *first)
    w.write_chunk(*first, arr)
    del w  # "crash": never committed
    assert not out.exists() and D.partial_path(out).exists()
    w2 = _writer(out)
    assert w2.resumed and first not in w2.pending() and len(w2.pending()) == 2
    for a, b in w2.pending():
        w2.write_chunk(a, b, _arrays(rng, a, b))
    w2.commit()
    np.testing.assert_array_equal(D.load_dataset(out).silhouettes[first[0]:first[1]], arr["silhouettes"])
    # a partial with other parameters is discarded
    out2 = tmp_path / "ds2"
    w = _writer(out2, key="old")
    w.write_chunk(0, 8, _arrays(rng, 0, 8))
    del w  # "crash" again (its lock goes with it)
    w3 = _writer(out2, key="new")
    assert not w3.resumed and len(w3.pending()) == 3
    with pytest.raises(RuntimeError, match="chunks still missing"):
        w3.commit()
    w3.abort()
    assert not D.partial_path(out2).exists()


def test_existing_output_and_bad_chunks(tmp_path):
    out = tmp_path / "ds"
    _write_all(out)
    with pytest.raises(FileExistsError, match="overwrite"):
        _writer(out)
    ref2 = _write_all_overwrite(out)
    np.testing.assert_array_equal(D.load_dataset(out).poses, ref2)
    other = tmp_path / "notes"
    other.mkdir()
    (other / "x.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a gidrmbo dataset"):
        _writer(other, overwrite=True)
    w = _writer(tmp_path / "ds3")
    rng = np.random.default_rng(0)
    bad = _arrays(rng, 0, 8)
    bad["poses"] = bad["poses"][:, :39]
    with pytest.raises(ValueError, match="'poses'"):
        w.write_chunk(0, 8, bad)
    with pytest.raises(ValueError, match="chunk ranges"):
        w.write_chunk(0, 5, _arrays(rng, 0, 5))


def _write_all_overwrite(out):
    rng = np.random.default_rng(7)
    w = _writer(out, overwrite=True)
    poses = []
    for a, b in w.pending():
        arr = _arrays(rng, a, b)
        poses.append(arr["poses"])
        w.write_chunk(a, b, arr)
    w.commit()
    assert not list(out.parent.glob("ds.old-*")) and not list(out.parent.glob(".ds.*"))
    return np.concatenate(poses)


@pytest.mark.parametrize("breakage,field", [
    ("drop_meta_fps", "'fps'"), ("meta_not_json", "not valid JSON"), ("camera_missing_K", "'K'"),
    ("drop_array", "'depth'"), ("wrong_frames", "'poses' has shape"), ("nan_pose", "'poses'"),
])
def test_validation_names_file_and_field(tmp_path, breakage, field):
    out = tmp_path / "ds"
    _write_all(out)
    meta_p, cam_p = out / "metadata.json", out / "cameras.json"
    meta = json.loads(meta_p.read_text())
    if breakage == "drop_meta_fps":
        del meta["fps"]
        meta_p.write_text(json.dumps(meta))
    elif breakage == "meta_not_json":
        meta_p.write_text("{ nope")
    elif breakage == "camera_missing_K":
        cams = json.loads(cam_p.read_text())
        del cams["cameras"][1]["K"]
        cam_p.write_text(json.dumps(cams))
    elif breakage == "drop_array":
        root = zarr.open_group(out / "data.zarr", mode="r+")
        del root["depth"]
        # depth gone but parts kept: still valid (optional arrays) -> break poses instead
        meta["frames"] = T
        meta_p.write_text(json.dumps(meta))
        assert D.open_dataset(out).depth is None
        del root["poses"]
        field = "'poses'"
    elif breakage == "wrong_frames":
        meta["frames"] = T + 1
        meta_p.write_text(json.dumps(meta))
    elif breakage == "nan_pose":
        root = zarr.open_group(out / "data.zarr", mode="r+")
        root["poses"][3, 7] = np.nan
    with pytest.raises((ValueError, FileNotFoundError)) as e:
        D.load_dataset(out)
    msg = str(e.value)
    assert field in msg and "\n" not in msg
    assert str(out) in msg


def test_missing_directory_mentions_partial(tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(FileNotFoundError, match="no such dataset"):
        D.open_dataset(out)
    w = _writer(out)
    w.write_chunk(0, 8, _arrays(np.random.default_rng(0), 0, 8))
    with pytest.raises(FileNotFoundError, match="resume"):
        D.open_dataset(out)
