"""Asset fetch: pinned checksums, atomic cache writes, one-line errors offline; no network needed."""
from __future__ import annotations

import hashlib
import shutil
import zipfile

import pytest

from scenes import assets as A


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


@pytest.fixture
def fake(tmp_path, monkeypatch):
    """A tiny wheel with two members, a fake asset pinning it, a private cache, a local downloader."""
    members = {"pkg/data/a.txt": b"alpha\n" * 100, "pkg/data/sub/b.bin": bytes(range(256)) * 10}
    wheel = tmp_path / "src" / "fakepkg-1.0-py3-none-any.whl"
    wheel.parent.mkdir()
    with zipfile.ZipFile(wheel, "w") as z:
        for k, v in members.items():
            z.writestr(k, v)
        z.writestr("pkg/other.txt", b"not wanted")
    asset = A.Asset("fake", "fakepkg", "1.0", wheel.name, _sha(wheel.read_bytes()), wheel.stat().st_size,
                    {k: _sha(v) for k, v in members.items()}, licence="CC0", attribution="a test")
    monkeypatch.setitem(A.ASSETS, "fake", asset)
    monkeypatch.setenv("GIDRMBO_CACHE", str(tmp_path / "cache"))
    calls = []

    def download(a, dest, progress=True):
        calls.append(a.requirement)
        out = dest / a.wheel
        shutil.copy(wheel, out)
        return out

    monkeypatch.setattr(A, "_download", download)
    return asset, members, wheel, calls, tmp_path


def test_fetch_extracts_only_the_pinned_members_atomically(fake):
    asset, members, wheel, calls, tmp = fake
    assert not A.is_present("fake") and sorted(A.missing("fake")) == sorted(members)
    with pytest.raises(FileNotFoundError, match="gidrmbo assets fetch fake"):
        A.path("fake", "a.txt", fetch_missing=False)
    root = A.fetch("fake", progress=False)
    assert root == tmp / "cache" / "fakepkg-1.0"
    for k, v in members.items():
        assert (root / k).read_bytes() == v
    assert not (root / "pkg" / "other.txt").exists()
    leftovers = [p for p in root.rglob("*") if p.name.endswith(".part") or p.name.startswith(".fetch-")
                 or p.suffix == ".whl"]
    assert leftovers == []
    assert A.is_present("fake")
    A.fetch("fake", progress=False)  # present: no second download
    assert calls == ["fakepkg==1.0"]
    assert A.path("fake", "b.bin") == root / "pkg/data/sub/b.bin"


def test_half_downloaded_or_corrupt_file_never_counts_and_is_repaired(fake):
    asset, members, wheel, calls, tmp = fake
    target = A.member_path("fake", "pkg/data/a.txt")
    target.parent.mkdir(parents=True)
    target.write_bytes(members["pkg/data/a.txt"][:50])  # truncated copy at the final name
    (target.parent / "sub").mkdir()
    part = A.member_path("fake", "pkg/data/sub/b.bin").with_name("b.bin.part")
    part.write_bytes(b"partial")  # an interrupted extraction
    assert sorted(A.missing("fake")) == sorted(members)
    p = A.path("fake", "a.txt", progress=False)  # fetches on first use
    assert p.read_bytes() == members["pkg/data/a.txt"]
    assert A.is_present("fake") and len(calls) == 1


def test_checksum_mismatch_is_one_line_and_stores_nothing(fake, monkeypatch):
    asset, members, wheel, calls, tmp = fake
    bad = {**asset.files, "pkg/data/a.txt": "0" * 64}
    monkeypatch.setitem(A.ASSETS, "fake", A.Asset(asset.name, asset.package, asset.version, asset.wheel,
                                                    asset.wheel_sha256, asset.wheel_size, bad))
    with pytest.raises(A.AssetError) as e:
        A.fetch("fake", progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "sha256 mismatch" in msg and "pkg/data/a.txt" in msg
    assert not A.member_path("fake", "pkg/data/a.txt").exists()
    assert not list((tmp / "cache").rglob("*.part"))
    # a wrong wheel checksum is caught before anything is extracted
    monkeypatch.setitem(A.ASSETS, "fake", A.Asset(asset.name, asset.package, asset.version, asset.wheel,
                                                    "f" * 64, asset.wheel_size, asset.files))
    with pytest.raises(A.AssetError, match=r"fakepkg-1.0-py3-none-any.whl: sha256 mismatch"):
        A.fetch("fake", progress=False)
    assert not any(p.is_file() for p in (tmp / "cache").rglob("*"))


def test_offline_gives_one_clear_line(fake, monkeypatch):
    """The real downloader (pip) against an unreachable index: one line that says offline."""
    asset, members, wheel, calls, tmp = fake
    monkeypatch.undo()  # the real _download; re-apply the fake asset and cache
    monkeypatch.setitem(A.ASSETS, "fake", asset)
    monkeypatch.setenv("GIDRMBO_CACHE", str(tmp / "cache"))
    monkeypatch.setenv("PIP_CONFIG_FILE", "/dev/null")
    monkeypatch.setenv("PIP_INDEX_URL", "http://127.0.0.1:9/simple")
    monkeypatch.setenv("PIP_NO_CACHE_DIR", "1")
    monkeypatch.delenv("PIP_FIND_LINKS", raising=False)
    monkeypatch.delenv("PIP_EXTRA_INDEX_URL", raising=False)
    with pytest.raises(A.AssetError) as e:
        A.fetch("fake", progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "fakepkg==1.0" in msg and "offline" in msg
    assert not A.is_present("fake")


def test_cli_reports_errors_as_one_line(fake, capsys, monkeypatch):
    from tools.cli import main

    asset, members, wheel, calls, tmp = fake
    assert main(["assets", "list"]) == 0
    out = capsys.readouterr().out
    assert "fake" in out and "missing" in out
    assert main(["assets", "path", "fake", "a.txt", "--no-fetch"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "gidrmbo assets fetch fake" in err
    assert main(["assets", "fetch", "fake", "--quiet"]) == 0
    assert main(["assets", "path", "fake", "a.txt"]) == 0
    assert capsys.readouterr().out.strip().endswith("pkg/data/a.txt")
    monkeypatch.setattr(A, "_download", lambda *a, **k: (_ for _ in ()).throw(A.AssetError("cannot fetch x (offline?)")))
    monkeypatch.setitem(A.ASSETS, "fake", A.Asset(asset.name, asset.package, "2.0", asset.wheel,
                                                    asset.wheel_sha256, asset.wheel_size, asset.files))
    assert main(["assets", "fetch", "fake", "--quiet"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_attributions_and_places(monkeypatch, tmp_path):
    att = A.attributions()
    assert {"deepmimic", "makehuman", "cmu-bvh"} <= set(att)
    assert "CC0" in att["makehuman"]["licence"] and "zlib" in att["deepmimic"]["licence"]
    assert "anny==0.6.2" in att["makehuman"]["source"]
    monkeypatch.delenv("GIDRMBO_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert A.cache_dir() == tmp_path / "gidrmbo"
    monkeypatch.setenv("GIDRMBO_CACHE", str(tmp_path / "x"))
    assert A.cache_dir() == tmp_path / "x"
    monkeypatch.setenv("GIDRMBO_SHARED_DATA", str(tmp_path))
    assert A.shared_data_dir() == tmp_path
    # every pinned hash is a sha256 hex string
    for a in A.ASSETS.values():
        assert len(a.wheel_sha256) == 64 and all(len(h) == 64 for h in a.files.values())
