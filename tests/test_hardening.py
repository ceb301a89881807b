"""The worst cases of the hardening issue: concurrent writers, foreign folders, killed runs,
damaged or missing chunks, NaN markers, huge numbers, truncated containers."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import zarr

from scenes import atomic
from scenes.cameras import humaneva3, load_cameras, save_cameras
from scenes.motion import Motion
from tools import dataset as D
from tools.cli import main

T, W, H = 12, 32, 24
META = {"software_version": "test", "seed": 3, "subject": "S1", "fps": 30.0, "command_line": "test"}


def _chunk(rng, a, b):
    n = b - a
    return {"poses": rng.normal(size=(n, 40)) * 0.1, "markers3d": rng.normal(size=(n, 15, 3)) * 1000,
            "markers2d": rng.uniform(0, W, size=(n, 3, 15, 2)), "silhouettes": rng.random((n, 3, H, W)) < 0.3}


def _dataset(out, seed=0, key="k", **kw):
    rng = np.random.default_rng(seed)
    w = D.DatasetWriter(out, n_frames=T, cameras=humaneva3(W, H), metadata=dict(META, seed=seed), key=key, chunk=4,
                        **kw)
    for a, b in w.pending():
        w.write_chunk(a, b, _chunk(rng, a, b))
    return w.commit()


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _mark(path, pid):
    (path / atomic.TEMP_MARKER).write_text(json.dumps({"pid": pid, "host": atomic._HOST}))


# --- one writer per output -----------------------------------------------------------------------
def test_second_writer_of_the_same_dataset_is_refused_and_the_first_one_commits_alone(tmp_path):
    out = tmp_path / "ds"
    rng = np.random.default_rng(1)
    first = D.DatasetWriter(out, n_frames=T, cameras=humaneva3(W, H), metadata=META, key="seed1", chunk=4)
    with pytest.raises(FileExistsError, match="another gidrmbo process .* is writing it"):
        D.DatasetWriter(out, n_frames=T, cameras=humaneva3(W, H), metadata=META, key="seed2", chunk=4)
    arrays = [_chunk(rng, a, b) for a, b in first.pending()]
    for (a, b), arr in zip(first.pending(), arrays):
        first.write_chunk(a, b, arr)
    first.commit()
    np.testing.assert_array_equal(D.load_dataset(out).poses, np.concatenate([a["poses"] for a in arrays]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no lock file, no partial left


def test_generate_refuses_an_output_another_process_is_writing(tmp_path, capsys):
    out = tmp_path / "ds"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from scenes.atomic import DirLock; "
                               "lock = DirLock(sys.argv[1]).acquire(); print('locked', flush=True); time.sleep(60)", str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc = main(["generate", "--scene", "walk-loop", "--frames", "2", "--resolution", "32x24", "--seed", "7",
                   "--out", str(out), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1
        assert f"{out}: another gidrmbo process (pid {holder.pid}) is writing it" in err
        assert not out.exists() and not D.partial_path(out).exists()
    finally:
        holder.kill()
        holder.wait()


# --- nothing but the tool's own temporaries is deleted ---------------------------------------------
def test_a_foreign_partial_folder_is_never_deleted(tmp_path):
    out = tmp_path / "ds"
    D.partial_path(out).mkdir()
    (D.partial_path(out) / "thesis.tex").write_text("years of work")
    with pytest.raises(FileExistsError, match="not an unfinished gidrmbo dataset"):
        _dataset(out)
    assert (D.partial_path(out) / "thesis.tex").read_text() == "years of work"


def test_overwrite_refuses_a_dataset_folder_holding_user_files(tmp_path):
    out = _dataset(tmp_path / "ds")
    (out / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"holds files gidrmbo did not write \(notes.txt\)"):
        _dataset(out, seed=2, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine" and D.open_dataset(out).metadata["seed"] == 0


def test_estimate_and_report_refuse_folders_that_only_look_like_theirs(tmp_path):
    from tools.experiments import check_run_replaceable
    from tools.report import check_report_replaceable

    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"format": "gidrmbo-run"}))
    (run / "data.csv").write_text("1,2")
    with pytest.raises(FileExistsError, match="did not write"):
        check_run_replaceable(run)
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "report.md").write_text("my own report")
    with pytest.raises(FileExistsError, match="not a gidrmbo report folder"):
        check_report_replaceable(notes)
    assert (notes / "report.md").read_text() == "my own report" and (run / "data.csv").exists()


def test_remove_temp_refuses_an_unmarked_folder(tmp_path):
    with pytest.raises(FileExistsError, match="not a gidrmbo temporary"):
        atomic.remove_temp(tmp_path)
    assert tmp_path.exists()


# --- leftovers of killed runs ----------------------------------------------------------------------
def test_leftovers_of_a_killed_swap_are_repaired_by_the_next_run(tmp_path):
    out = _dataset(tmp_path / "ds")
    dead = _dead_pid()
    old = tmp_path / ".ds.old-abc123"  # killed between "move the old dataset away" and "move the new one in"
    old.mkdir()
    _mark(old, dead)
    out.rename(old / "previous")
    stale = tmp_path / ".run.partial-xyz"  # a run killed while it was written
    stale.mkdir()
    _mark(stale, dead)
    (stale / "run.json").write_text("{}")
    alive = tmp_path / ".run.partial-live"  # one of a process that still runs: kept
    alive.mkdir()
    _mark(alive, atomic.os.getpid())
    notes = atomic.clean_stale(out)
    assert any("restored" in n for n in notes) and D.open_dataset(out).metadata["seed"] == 0
    assert not old.exists()
    assert atomic.clean_stale(tmp_path / "run") == [f"removed {stale}, left by killed process {dead}"]
    assert alive.exists() and not stale.exists()


def test_the_next_writer_cleans_killed_leftovers(tmp_path):
    out = _dataset(tmp_path / "ds")
    leftover = tmp_path / ".ds.old-1"  # killed after the swap, before the old dataset was deleted
    leftover.mkdir()
    _mark(leftover, _dead_pid())
    (leftover / "previous").mkdir()
    _dataset(out, seed=5, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"] and D.open_dataset(out).metadata["seed"] == 5


# --- verify and the readers -----------------------------------------------------------------------
def _chunk_file(ds, name="silhouettes", i=1):
    return ds / "data.zarr" / D.chunk_key(name, 4 if name == "silhouettes" else 2, i)


@pytest.mark.parametrize("damage", ["truncated", "removed", "flipped"])
def test_verify_names_a_damaged_chunk_and_readers_refuse_it(tmp_path, capsys, damage):
    ds = _dataset(tmp_path / "ds")
    assert main(["verify", str(ds)]) == 0
    assert "all present and matching" in capsys.readouterr().out
    f = _chunk_file(ds)
    data = f.read_bytes()
    if damage == "truncated":
        f.write_bytes(data[: len(data) // 2])
    elif damage == "removed":
        f.unlink()
    else:
        b = bytearray(data)
        b[len(b) // 2] ^= 0x10
        f.write_bytes(bytes(b))
    assert main(["verify", str(ds)]) == 1
    out = capsys.readouterr().out
    assert str(f) in out and ("missing" if damage == "removed" else "does not match its checksum") in out
    if damage == "removed":  # refused at open, never read as zeros
        with pytest.raises(ValueError, match="array 'silhouettes' chunk 1 .* is missing"):
            D.open_dataset(ds)
    else:
        lazy = D.open_dataset(ds)
        np.asarray(lazy.silhouettes[0:4])  # the intact chunk reads
        with pytest.raises(ValueError, match=r"array 'silhouettes' chunk 1 \(frames 4:8\) does not match"):
            lazy.silhouettes[5]


def test_verify_of_a_folder_that_is_not_a_dataset_is_one_line_exit_2(tmp_path, capsys):
    assert main(["verify", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("field,value", [("fps", 0), ("fps", -30.0), ("chunk_frames", 0), ("frames", 0)])
def test_metadata_out_of_range_is_refused(tmp_path, field, value):
    ds = _dataset(tmp_path / "ds")
    meta = json.loads((ds / "metadata.json").read_text())
    meta[field] = value
    (ds / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=f"metadata.json: field '{field}' must be"):
        D.open_dataset(ds)


def test_nan_in_markers3d_is_refused_at_open(tmp_path):
    ds = _dataset(tmp_path / "ds")
    arr = zarr.open_group(ds / "data.zarr", mode="r+")["markers3d"]
    with zarr.config.set({"array.write_empty_chunks": True}):
        arr[6, 3, 1] = np.nan
    sums = json.loads((ds / "checksums.json").read_text())  # even with its checksum brought up to date
    key = D.chunk_key("markers3d", 3, 1)
    sums["files"][key] = atomic.sha256_file(ds / "data.zarr" / key)
    (ds / "checksums.json").write_text(json.dumps(sums))
    with pytest.raises(ValueError, match="array 'markers3d' has a non-finite value at frame 6"):
        D.open_dataset(ds)


# --- loaders: truncated containers, huge numbers, deep nesting, memory --------------------------------
def test_truncated_motion_and_model_files_are_one_line(tmp_path):
    from estimator.activities import load_model
    from estimator.gidrm import GIDRM

    p = tmp_path / "m.npz"
    Motion(np.zeros((5, 40)), 30.0).save(p)
    data = p.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        p.write_bytes(data[:cut])
        for load in (Motion.load, GIDRM.load, load_model):
            with pytest.raises(ValueError) as e:
                load(p)
            assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_a_motion_with_a_tiny_frame_rate_cannot_blow_up_resampling(tmp_path):
    p = tmp_path / "slow.npz"
    atomic.save_npz(p, {"fps": 1e-6}, {"poses": np.zeros((10, 40))})
    with pytest.raises(ValueError, match=r"field 'fps' must be a number in \[1, 10000\]"):
        Motion.load(p)
    with pytest.raises(ValueError, match="more than the limit"):
        Motion(np.zeros((10, 40)), 1.0).resample(1e6)


def test_npz_header_announcing_a_huge_array_is_refused_before_allocation(tmp_path):
    from tools.fuzz import mutate

    p = tmp_path / "huge.npz"
    mutate.write_npz(p, {"header": json.dumps({"fps": 30}),
                         "poses": mutate.npy_bytes(descr="<f8", shape=(2**40, 40), payload=b"\0" * 64)})
    with pytest.raises(ValueError, match="array 'poses': shape .* more than the limit"):
        Motion.load(p)


@pytest.mark.parametrize("edit,field", [
    (lambda c: c.update(width=10**400), "'width'"),
    (lambda c: c.update(t=[0.0, 0.0, 1e308]), "'t'"),
    (lambda c: c.update(K=[[1e308, 0, 1], [0, 1, 1], [0, 0, 1]]), "'K'"),
])
def test_camera_files_with_huge_numbers_are_refused(tmp_path, edit, field):
    p = tmp_path / "cams.json"
    save_cameras(humaneva3(64, 48), p)
    doc = json.loads(p.read_text())
    edit(doc["cameras"][1])
    p.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=rf"cameras\[1\]: field {field}"):
        load_cameras(p)


def test_deeply_nested_json_is_one_line(tmp_path):
    p = tmp_path / "cams.json"
    p.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ValueError, match="nested too deeply"):
        load_cameras(p)


def test_a_wrong_shaped_model_array_is_refused(tmp_path):
    from estimator.gidrm import GIDRM
    from scenes.presets import make_scene

    p = tmp_path / "model.npz"
    GIDRM(max_iter=3).fit(make_scene("walk-loop", frames=60, fps=30.0)).save(p)
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["pose.backmap.W_D"] = arrays["pose.backmap.W_D"][:, :2]
    np.savez(p, **arrays)
    with pytest.raises(ValueError, match=r"array 'pose.backmap.W_D' has shape \(\d+, 2\), expected \(\d+, 3\)"):
        GIDRM.load(p)


def test_a_run_keeps_its_dataset_absolute_so_report_works_from_anywhere(tmp_path, monkeypatch):
    from tools.experiments import read_run, run_estimation
    from tools.report import write_report

    monkeypatch.chdir(tmp_path)
    _dataset(tmp_path / "ds")
    run_estimation("ds", "run", tracker="pf", frames="0:3", backend="cpu", budget=4, progress=False)
    assert read_run(tmp_path / "run")["settings"]["dataset"] == str(tmp_path / "ds")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out = write_report([tmp_path / "run"], "report", overlay_frames=2)
    assert sorted(p.name for p in out.iterdir()) == ["errors.png", "overlay_run.png", "report.html", "report.md",
                                                     "summary.json"]
    assert sorted(p.name for p in elsewhere.iterdir()) == ["report"]


def test_a_killed_writers_temporary_file_is_removed_by_the_next_writer(tmp_path):
    dead, own = _dead_pid(), atomic.os.getpid()
    left = tmp_path / f".m.npz.tmp-{atomic._HOST_TAG}-{dead}"
    writing = tmp_path / f".m.npz.tmp-{atomic._HOST_TAG}-{own}.partial"  # this process's: kept
    other = tmp_path / ".m.npz.tmp-otherhost-1"  # another host's: kept
    for p in (left, writing, other):
        p.write_bytes(b"half a file")
    Motion(np.zeros((3, 40)), 30.0).save(tmp_path / "m.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([writing.name, other.name, "m.npz"])


def test_a_sparse_sub_model_state_is_checked_too(tmp_path):
    from estimator.gidrm import GIDRM
    from estimator.sparse_gpdm import SparseGPDM
    from scenes.presets import make_scene

    m = GIDRM(max_iter=2).fit(make_scene("walk-loop", frames=60, fps=30.0))
    g = m.pose_.gpdm_
    seqs = np.split(g.Y_ + g.mean_, np.cumsum(g.lengths_)[:-1])
    m.pose_.gpdm_ = SparseGPDM(q=3, max_iter=0, n_inducing=10, cyclic=True).fit(seqs)
    p = tmp_path / "sparse.npz"
    m.save(p)
    assert GIDRM.load(p).pose_.gpdm_.kind == "sparse"
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    for key, bad, match in (("pose.gpdm.Z", arrays["pose.gpdm.Z"][:, :2], "has shape"),
                            ("pose.gpdm.inducing_index", arrays["pose.gpdm.inducing_index"] + 10**6, "must hold frame indices")):
        np.savez(p, **{**arrays, key: bad})
        with pytest.raises(ValueError, match=f"array '{key}' {match}"):
            GIDRM.load(p)
