"""`gidrmbo generate --workers N / --scheduler`: Dask workers give the same dataset bit for bit,
resume renders only the missing chunks, a bad scheduler address is a one-line error."""
import json

import numpy as np
import pytest
import zarr

from tools import dataset as D
from tools import parallel
from tools.cli import main

SMALL = ["--scene", "walk-loop", "--subject", "S2", "--seed", "1", "--frames", "20", "--chunk", "4",
         "--resolution", "160x120", "--depth", "--parts", "--quiet"]
N_CHUNKS = 5


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "ds"
    assert main(["generate", "--out", str(out)] + SMALL) == 0
    return D.load_dataset(out)


def test_two_workers_bit_for_bit_as_one(serial, tmp_path, monkeypatch):
    probes = []
    fill = parallel.fill_parallel

    def spy(writer, job, Y, client, **kw):  # the real fill, then ask each worker about itself
        rendered = fill(writer, job, Y, client, **kw)
        probes.extend(client.run(parallel._worker_probe).values())
        return rendered

    monkeypatch.setattr(parallel, "fill_parallel", spy)
    out = tmp_path / "ds"
    assert main(["generate", "--out", str(out), "--workers", "2"] + SMALL) == 0
    assert not D.partial_path(out).exists() and not (out / "progress.json").exists()
    ds = D.load_dataset(out)
    assert set(ds.arrays) == set(serial.arrays) == {"poses", "markers3d", "markers2d", "silhouettes", "depth",
                                                    "parts"}
    for name, ref in serial.arrays.items():
        got = ds.arrays[name]
        assert got.dtype == ref.dtype and got.shape == ref.shape
        np.testing.assert_array_equal(got, ref, err_msg=name)
    assert ds.silhouettes.any(axis=(2, 3)).all()
    assert "--workers 2" in ds.metadata["command_line"]
    # two separate, freshly started processes (not forks of this one, which has held GL contexts),
    # each creating its renderer (GL context) once, not once per chunk
    assert len(probes) == 2
    assert all(p["token"] != parallel._PROCESS_TOKEN for p in probes)
    assert len({p["pid"] for p in probes}) == 2
    assert all(p["created"] <= 1 for p in probes) and sum(p["created"] for p in probes) >= 1


def test_interrupted_parallel_run_resumes_with_only_missing_chunks(serial, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    mark_done = D.DatasetWriter.mark_done

    def interrupt_after_two(self, a, b):  # Ctrl-C in the parent after two chunks are recorded
        if len(self.done) == 2:
            raise KeyboardInterrupt
        mark_done(self, a, b)

    monkeypatch.setattr(D.DatasetWriter, "mark_done", interrupt_after_two)
    assert main(["generate", "--out", str(out), "--workers", "2"] + SMALL) == 130
    monkeypatch.undo()
    tmp = D.partial_path(out)
    assert not out.exists() and tmp.exists()
    done = [tuple(r) for r in json.loads((tmp / "progress.json").read_text())["done"]]
    assert len(done) == 2
    # the recorded chunks' files: a resumed run must leave them alone (same inode, same mtime)
    def stamps(root):
        return {(a, b): [(f.stat().st_ino, f.stat().st_mtime_ns)
                         for f in sorted((root / "data.zarr").glob(f"*/c/{a // 4}/**/*")) if f.is_file()]
                for a, b in done}
    before = stamps(tmp)
    assert all(len(v) == 6 for v in before.values())  # poses, markers3d, markers2d, silhouettes, depth, parts
    assert main(["generate", "--out", str(out), "--workers", "2"] + SMALL) == 0
    assert stamps(out) == before  # not rendered again
    ds = D.load_dataset(out)
    rendered = np.ones(20, bool)
    for a, b in done:
        rendered[a:b] = False
    assert rendered.sum() == 20 - 8
    np.testing.assert_array_equal(ds.silhouettes[rendered], serial.silhouettes[rendered])
    for name in ("poses", "markers2d", "depth", "parts"):
        np.testing.assert_array_equal(ds.arrays[name], serial.arrays[name], err_msg=name)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1", "foo://bar", "tcp://host-without-port"])
def test_bad_scheduler_one_line_error_no_dataset(tmp_path, capsys, monkeypatch, address):
    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "ds"
    rc = main(["generate", "--out", str(out), "--scheduler", address] + SMALL)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("gidrmbo generate: error: --scheduler:") and address in err
    assert len(err.splitlines()) == 1
    assert not out.exists() and not D.partial_path(out).exists()


def test_bad_workers_count(tmp_path, capsys):
    assert main(["generate", "--out", str(tmp_path / "ds"), "--workers", "0"] + SMALL) == 2
    assert "--workers" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()
