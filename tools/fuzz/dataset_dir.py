"""Fuzz family ``dataset``: damaged dataset folders (metadata.json, cameras.json, checksums.json,
the Zarr store's metadata and chunks) read by ``gidrmbo show DIR --frames 0:8 --out PNG``, which
reads every chunk of the seed dataset (8 frames, chunks of 4, no depth or parts images)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, camera_json, cases_dir, mutate

FAMILY = "dataset"
ARRAYS = ("poses", "markers3d", "markers2d", "silhouettes")


def seed_dir(workdir: Path) -> Path:
    """A valid dataset: walk-loop, 8 frames, humaneva3 at 32x24 px, chunks of 4 frames; made once."""
    path = Path(workdir) / "seed_dataset"
    if not path.exists():
        from tools.cli import main

        rc = main(["generate", "--scene", "walk-loop", "--frames", "8", "--resolution", "32x24", "--chunk", "4",
                   "--out", str(path), "--quiet"])
        if rc:
            raise RuntimeError(f"the seed dataset {path} could not be generated (exit code {rc})")
    return path


_META_BAD = {
    "fps": ["0", "-30", "NaN", "1e400", "\"30\"", "null", "0.001", "1e9"],
    "chunk_frames": ["0", "-4", "3", "\"4\"", "1.5", "null", "1" + "0" * 30],
    "frames": ["0", "9", "7", "-8", "\"8\"", "1e400", "10000000000"],
    "resolution": ["[0, 24]", "[32]", "\"32x24\"", "[1000000000, 24]", "[32, 24.5]", "[64, 24]"],
    "format": ["\"gidrmbo-run\"", "3"],
    "format_version": ["3", "0", "\"2\"", "1e400"],
    "layout_version": ["\"9.0\"", "4"],
    "subject": ["5", "[\"S1\"]", "\"" + "S" * 100 + "\""],
    "seed": ["\"zero\"", "1.5"],
}


def _metadata(rng, text: str) -> tuple[str, str, str | None]:
    k = int(rng.integers(0, 3))
    if k == 0:
        key = sorted(_META_BAD)[int(rng.integers(len(_META_BAD)))]
        v = _META_BAD[key][int(rng.integers(len(_META_BAD[key])))]
        return f"metadata.{key} = {v[:16]}", mutate.json_replace(text, key, v), key
    if k == 1:
        key = sorted(_META_BAD)[int(rng.integers(len(_META_BAD)))]
        d = json.loads(text)
        del d[key]
        return f"metadata without {key}", json.dumps(d), key
    return mutate.damaged_json(rng, text, "metadata.json")


def _chunk_files(ds: Path) -> list[Path]:
    return sorted(p for name in ARRAYS for p in (ds / "data.zarr" / name / "c").rglob("*") if p.is_file())


def _array_of(ds: Path, f: Path) -> str:
    return f.relative_to(ds / "data.zarr").parts[0]


def _rewrite_with(ds: Path, name: str, rng) -> str:
    """Write a non-finite value into array ``name`` (pose or marker) and record the new chunk's
    checksum, as a writer with a bug would: only the value check can catch it."""
    import hashlib

    import zarr

    a = zarr.open_group(ds / "data.zarr", mode="r+")[name]
    idx = tuple(int(rng.integers(s)) for s in a.shape)
    a[idx] = [np.nan, np.inf, -np.inf][int(rng.integers(3))]
    key = "/".join([name, "c", str(idx[0] // 4)] + ["0"] * (a.ndim - 1))
    if (ds / "checksums.json").exists():
        doc = json.loads((ds / "checksums.json").read_text())
        doc["files"][key] = hashlib.sha256((ds / "data.zarr" / key).read_bytes()).hexdigest()
        (ds / "checksums.json").write_text(json.dumps(doc))
    return f"{name}{list(idx)} non-finite (checksum updated)"


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    seed = seed_dir(workdir)
    meta_text = (seed / "metadata.json").read_text()
    cams = json.loads((seed / "cameras.json").read_text())
    for i in range(n):
        d = cases_dir(workdir, i)
        ds, out = d / "ds", d / "sheet.png"
        shutil.copytree(seed, ds)
        k = int(rng.integers(0, 9))
        if k == 6 and not (ds / "checksums.json").exists():  # a dataset of format 1 (none): damage a chunk
            k = 1
        field = None
        if k == 0:
            label, text, field = _metadata(rng, meta_text)
            (ds / "metadata.json").write_text(text)
        elif k in (1, 2, 3):  # the chunks: removed, truncated, a flipped byte, garbage, swapped
            files = _chunk_files(ds)
            f = files[int(rng.integers(len(files)))]
            field = _array_of(ds, f)
            data = f.read_bytes()
            how = int(rng.integers(5))
            if how == 0:
                f.unlink()
            elif how == 1:
                f.write_bytes(data[: int(rng.integers(0, len(data)))])
            elif how == 2:
                b = bytearray(data)
                b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
                f.write_bytes(bytes(b))
            elif how == 3:
                f.write_bytes(mutate.garbage(rng, 256) + b"x")
            else:
                other = [g for g in files if _array_of(ds, g) == field and g != f][0]
                f.write_bytes(other.read_bytes())
                other.write_bytes(data)
            label = f"{f.relative_to(ds)}: {['removed', 'truncated', 'byte flipped', 'garbage', 'swapped'][how]}"
        elif k == 4:
            field = ARRAYS[int(rng.integers(len(ARRAYS)))]
            zj = ds / "data.zarr" / field / "zarr.json"
            doc = json.loads(zj.read_text())
            how = int(rng.integers(5))
            if how == 0:
                doc["shape"][0] += 1
            elif how == 1:
                doc["data_type"] = "int16" if doc["data_type"] != "int16" else "float32"
            elif how == 2:
                doc["chunk_grid"]["configuration"]["chunk_shape"][0] = 3
            elif how == 3:
                doc["codecs"] = [{"name": "no-such-codec"}]
            text = json.dumps(doc) if how < 4 else zj.read_text()[: int(rng.integers(0, 40))]
            zj.write_text(text)
            label = f"{field}/zarr.json: {['shape', 'dtype', 'chunk shape', 'codec', 'truncated'][how]}"
        elif k == 5:
            c = int(rng.integers(len(cams["cameras"])))
            label, cam, field, raw = camera_json._camera_mutation(rng, cams["cameras"][c])
            marker = "\u0000MARK\u0000"
            if raw is not None:
                cam[field] = marker
            text = json.dumps(dict(cams, cameras=[cam if j == c else x for j, x in enumerate(cams["cameras"])]))
            (ds / "cameras.json").write_text(text.replace(json.dumps(marker), raw) if raw is not None else text)
            label = f"cameras.json cameras[{c}]: {label}"
        elif k == 6:
            how = int(rng.integers(4))
            cj = ds / "checksums.json"
            if how == 0:
                cj.unlink()
                field, label = "checksums.json", "checksums.json removed"
            elif how == 1:
                cj.write_text(cj.read_text()[: int(rng.integers(0, 200))])
                field, label = "checksums.json", "checksums.json truncated"
            elif how == 2:
                doc = json.loads(cj.read_text())
                keys = sorted(k2 for k2 in doc["files"] if "/c/" in k2)
                key = keys[int(rng.integers(len(keys)))]
                doc["files"][key] = "0" * 64
                cj.write_text(json.dumps(doc))
                field, label = key.split("/")[0], f"checksum of {key} changed"
            else:
                cj.write_text(json.dumps({"files": [1, 2]}))
                field, label = "files", "checksums.json files not an object"
        elif k == 7:
            field = ["poses", "markers3d", "markers2d"][int(rng.integers(3))]
            label = _rewrite_with(ds, field, rng)
        else:
            gone = ["metadata.json", "cameras.json", "data.zarr", "data.zarr/zarr.json"][int(rng.integers(4))]
            p = ds / gone
            shutil.rmtree(p) if p.is_dir() else p.unlink()
            field, label = gone.split("/")[0], f"{gone} removed"
        yield Case(label, ["show", str(ds), "--frames", "0:8", "--out", str(out)], ds, out, field, d)
