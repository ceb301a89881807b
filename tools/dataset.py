"""The gidrmbo dataset format: a directory with a Zarr v3 store and two JSON files beside it.

    DIR/
      data.zarr/      Zarr v3 group; every array chunked by frame ranges (``chunk`` frames, full in
                      the other dims), Blosc-zstd compressed (bit-shuffled for masks):
        poses        (T, 40)        float64  mm / radians, see ``gidrmbo layout``
        markers3d    (T, 15, 3)     float64  world mm, order of scenes.layout.MARKERS
        markers2d    (T, C, 15, 2)  float64  px (u right, v down, pixel centres at integers)
        silhouettes  (T, C, H, W)   bool
        depth        (T, C, H, W)   float32  camera z in mm, 0 = background      (optional)
        parts        (T, C, H, W)   uint8    0 = background, i + 1 = part i       (optional)
      cameras.json    scenes.cameras.save_cameras format, C cameras at W x H
      metadata.json   format, version, layout version, software version, seed, command line,
                      subject, source, fps, frames, resolution, arrays, chunk, attributions

Writing goes to ``DIR.partial`` and is renamed to ``DIR`` when every chunk is written, so a
directory named ``DIR`` is always complete. ``DIR.partial/progress.json`` records the finished
frame ranges and a fingerprint of the inputs: a later writer with the same fingerprint resumes
(skips finished chunks). Chunks are independent objects in the store, so parallel writers can fill
disjoint frame ranges; only the progress file needs one owner. :class:`ChunkStore` (picklable,
from :meth:`DatasetWriter.store`) writes chunks from another process; the owner records them with
:meth:`DatasetWriter.mark_done` (see tools.parallel).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import layout
from scenes.cameras import Camera, cameras_to_json, load_cameras
from scenes.jsonio import read_json

FORMAT = "gidrmbo-dataset"
FORMAT_VERSION = 1
_MARKERS = len(layout.MARKERS)


def partial_path(out) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


def _atomic_json(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False))
    os.replace(tmp, path)


def array_specs(n_frames: int, n_cameras: int, width: int, height: int, depth: bool, parts: bool) -> dict:
    """name -> (shape, dtype) of the dataset's arrays."""
    T, C = n_frames, n_cameras
    specs = {
        "poses": ((T, layout.STATE_DIM), "float64"),
        "markers3d": ((T, _MARKERS, 3), "float64"),
        "markers2d": ((T, C, _MARKERS, 2), "float64"),
        "silhouettes": ((T, C, height, width), "bool"),
    }
    if depth:
        specs["depth"] = ((T, C, height, width), "float32")
    if parts:
        specs["parts"] = ((T, C, height, width), "uint8")
    return specs


def _compressor(dtype: str):
    from zarr.codecs import BloscCodec

    shuffle = "bitshuffle" if dtype in ("bool", "uint8") else "shuffle"
    return BloscCodec(cname="zstd", clevel=5, shuffle=shuffle)


def fingerprint(poses: np.ndarray, cameras: list[Camera], params: dict) -> str:
    """sha256 of what determines the arrays: poses, cameras and the rendering parameters."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(poses, dtype=np.float64).tobytes())
    h.update(cameras_to_json(cameras).encode())
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


@dataclass(frozen=True)
class ChunkStore:
    """Where and how to write whole chunks of a dataset's arrays; plain data, so it can be sent to
    another process (or machine sharing the file system) that writes its chunks directly.

    ``root`` is the Zarr store (``DIR.partial/data.zarr``), ``specs`` name -> (shape, dtype).
    """

    root: str
    n_frames: int
    chunk: int
    specs: dict

    def chunk_ranges(self) -> list[tuple[int, int]]:
        """Every chunk's frame range [start, stop)."""
        return [(s, min(s + self.chunk, self.n_frames)) for s in range(0, self.n_frames, self.chunk)]

    def check_range(self, start: int, stop: int) -> None:
        if (start, stop) not in self.chunk_ranges():
            raise ValueError(f"chunk [{start}, {stop}) is not one of the dataset's chunk ranges")

    def write(self, start: int, stop: int, arrays: dict) -> None:
        """Write frames [start, stop) of every array (exactly one chunk each; nothing is recorded)."""
        import zarr

        self.check_range(start, stop)
        missing = set(self.specs) - set(arrays)
        if missing:
            raise ValueError(f"chunk [{start}, {stop}): missing arrays {sorted(missing)}")
        checked = {}
        for name, (shape, dtype) in self.specs.items():
            a = np.asarray(arrays[name])
            want = (stop - start,) + tuple(shape[1:])
            if a.shape != want:
                raise ValueError(f"chunk [{start}, {stop}): array '{name}' has shape {a.shape}, expected {want}")
            checked[name] = a.astype(dtype, copy=False)
        group = zarr.open_group(self.root, mode="r+")
        for name, a in checked.items():
            group[name][start:stop] = a


class DatasetWriter:
    """Creates (or resumes) ``DIR.partial`` and renames it to ``DIR`` in :meth:`commit`.

    ``metadata`` is stored as metadata.json (the writer adds format, arrays and chunking).
    ``key`` is the resume fingerprint (see :func:`fingerprint`): an existing ``DIR.partial`` with the
    same key is resumed, one with another key is discarded and started afresh.
    """

    def __init__(self, out, *, n_frames: int, cameras: list[Camera], metadata: dict, key: str,
                 depth: bool = False, parts: bool = False, chunk: int = 16, overwrite: bool = False):
        import zarr

        self.out = Path(out)
        self.tmp = partial_path(self.out)
        if n_frames < 1:
            raise ValueError(f"frames: expected a positive number of frames, got {n_frames}")
        if chunk < 1:
            raise ValueError(f"chunk: expected a positive number of frames per chunk, got {chunk}")
        if self.out.exists() and not overwrite:
            raise FileExistsError(f"{self.out}: already exists (use --overwrite to replace it)")
        if self.out.exists() and not _is_dataset_dir(self.out):
            raise FileExistsError(f"{self.out}: exists and is not a gidrmbo dataset; refusing to replace it")
        w, h = cameras[0].resolution
        if any(c.resolution != (w, h) for c in cameras):
            raise ValueError("cameras: all cameras must share one resolution")
        self.n_frames, self.chunk, self.cameras = int(n_frames), int(chunk), list(cameras)
        self.specs = array_specs(self.n_frames, len(cameras), w, h, depth, parts)
        self.key = key
        self.resumed = False
        progress = self._read_progress()
        if progress is not None and progress.get("key") == key:
            self.done = {tuple(r) for r in progress.get("done", [])}
            self.resumed = True
            self.root = zarr.open_group(self.tmp / "data.zarr", mode="r+")
        else:
            if self.tmp.exists():
                shutil.rmtree(self.tmp)
            self.tmp.mkdir(parents=True)
            self.done = set()
            self.root = zarr.open_group(self.tmp / "data.zarr", mode="w", zarr_format=3)
            for name, (shape, dtype) in self.specs.items():
                chunks = (min(self.chunk, self.n_frames),) + shape[1:]
                self.root.create_array(name, shape=shape, chunks=chunks, dtype=dtype,
                                       compressors=_compressor(dtype), fill_value=0,
                                       dimension_names=_DIMS[name])
            (self.tmp / "cameras.json").write_text(cameras_to_json(self.cameras))
            meta = dict(metadata)
            meta.update({"format": FORMAT, "format_version": FORMAT_VERSION, "frames": self.n_frames,
                         "cameras": len(cameras), "resolution": [w, h], "chunk_frames": self.chunk,
                         "arrays": {n: {"shape": list(s), "dtype": d} for n, (s, d) in self.specs.items()}})
            meta.setdefault("layout_version", layout.LAYOUT_VERSION)
            _atomic_json(self.tmp / "metadata.json", meta)
            self._write_progress()

    def _read_progress(self):
        p = self.tmp / "progress.json"
        if not p.exists():
            return None
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def _write_progress(self) -> None:
        _atomic_json(self.tmp / "progress.json", {"key": self.key, "done": sorted(self.done)})

    def store(self) -> ChunkStore:
        """A picklable handle that writes chunks of this dataset from any process (absolute path)."""
        return ChunkStore(str((self.tmp / "data.zarr").resolve()), self.n_frames, self.chunk, dict(self.specs))

    def chunk_ranges(self) -> list[tuple[int, int]]:
        """Every chunk's frame range [start, stop)."""
        return [(s, min(s + self.chunk, self.n_frames)) for s in range(0, self.n_frames, self.chunk)]

    def pending(self) -> list[tuple[int, int]]:
        """Chunk ranges not written yet."""
        return [r for r in self.chunk_ranges() if r not in self.done]

    def write_chunk(self, start: int, stop: int, arrays: dict) -> None:
        """Write frames [start, stop) of every array (a whole chunk) and record it as done."""
        self.store().write(start, stop, arrays)
        self.mark_done(start, stop)

    def mark_done(self, start: int, stop: int) -> None:
        """Record chunk [start, stop) as written (by :meth:`write_chunk` or another process's
        :meth:`ChunkStore.write`) in progress.json."""
        self.store().check_range(start, stop)
        self.done.add((start, stop))
        self._write_progress()

    def commit(self) -> Path:
        """Rename ``DIR.partial`` to ``DIR`` (replacing an existing dataset) once every chunk is done."""
        if self.pending():
            raise RuntimeError(f"{self.tmp}: {len(self.pending())} chunks still missing; cannot commit")
        (self.tmp / "progress.json").unlink()
        if self.out.exists():
            old = self.out.with_name(self.out.name + f".old-{os.getpid()}")
            os.replace(self.out, old)
            os.replace(self.tmp, self.out)
            shutil.rmtree(old)
        else:
            os.replace(self.tmp, self.out)
        return self.out

    def abort(self) -> None:
        """Remove ``DIR.partial``."""
        shutil.rmtree(self.tmp, ignore_errors=True)


_DIMS = {"poses": ("frame", "dof"), "markers3d": ("frame", "marker", "xyz"),
         "markers2d": ("frame", "camera", "marker", "uv"),
         "silhouettes": ("frame", "camera", "v", "u"), "depth": ("frame", "camera", "v", "u"),
         "parts": ("frame", "camera", "v", "u")}


def _is_dataset_dir(path: Path) -> bool:
    try:
        return json.loads((path / "metadata.json").read_text()).get("format") == FORMAT
    except (OSError, json.JSONDecodeError, AttributeError):
        return False


# --- reading ----------------------------------------------------------------------------------------
@dataclass
class Dataset:
    """A dataset: ``arrays`` are zarr arrays (lazy, from :func:`open_dataset`) or numpy arrays
    (from :func:`load_dataset`); index them like numpy, e.g. ``ds.silhouettes[10:20]``."""

    path: Path
    metadata: dict
    cameras: list[Camera]
    arrays: dict = field(repr=False)

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        if name in ("depth", "parts"):
            return None
        raise AttributeError(name)

    @property
    def n_frames(self) -> int:
        return int(self.metadata["frames"])

    @property
    def fps(self) -> float:
        return float(self.metadata["fps"])

    @property
    def subject(self) -> str:
        return str(self.metadata["subject"])

    @property
    def resolution(self) -> tuple[int, int]:
        w, h = self.metadata["resolution"]
        return int(w), int(h)

    def motion(self):
        """The poses as a :class:`scenes.motion.Motion`."""
        from scenes.motion import Motion

        return Motion(np.asarray(self.arrays["poses"][:]), self.fps, self.subject,
                      str(self.metadata.get("source", self.path)), {"dataset": str(self.path)})

    def load(self) -> "Dataset":
        """Everything in memory (numpy arrays)."""
        return Dataset(self.path, self.metadata, self.cameras, {k: np.asarray(v[:]) for k, v in self.arrays.items()})


_REQUIRED_META = {"format": str, "format_version": int, "layout_version": str, "frames": int, "fps": (int, float),
                  "subject": str, "resolution": list, "chunk_frames": int, "seed": int, "software_version": str}


def open_dataset(path) -> Dataset:
    """Open a dataset lazily (zarr arrays, nothing loaded); validates files, fields, shapes and dtypes."""
    import zarr

    path = Path(path)
    if not path.is_dir():
        hint = f" (an unfinished one is at {partial_path(path)}; rerun generate to resume)" \
            if partial_path(path).exists() else ""
        raise FileNotFoundError(f"{path}: no such dataset directory{hint}")
    mpath = path / "metadata.json"
    meta = read_json(mpath, "missing (not a gidrmbo dataset)")
    if not isinstance(meta, dict):
        raise ValueError(f"{mpath}: expected a JSON object")
    for key, typ in _REQUIRED_META.items():
        if key not in meta:
            raise ValueError(f"{mpath}: missing field '{key}'")
        if not isinstance(meta[key], typ) or isinstance(meta[key], bool):
            raise ValueError(f"{mpath}: field '{key}' has the wrong type ({type(meta[key]).__name__})")
    if meta["format"] != FORMAT:
        raise ValueError(f"{mpath}: field 'format' must be {FORMAT!r}, got {meta['format']!r}")
    if meta["format_version"] > FORMAT_VERSION:
        raise ValueError(f"{mpath}: field 'format_version' is {meta['format_version']}; this gidrmbo reads "
                         f"up to {FORMAT_VERSION}")
    if meta["layout_version"].split(".")[0] != layout.LAYOUT_VERSION.split(".")[0]:
        raise ValueError(f"{mpath}: field 'layout_version' is {meta['layout_version']}, incompatible with "
                         f"{layout.LAYOUT_VERSION}")
    res = meta["resolution"]
    if len(res) != 2 or not all(isinstance(v, int) and v > 0 for v in res):
        raise ValueError(f"{mpath}: field 'resolution' must be [width, height] in px")
    cameras = load_cameras(path / "cameras.json")
    for i, c in enumerate(cameras):
        if c.resolution != tuple(res):
            raise ValueError(f"{path / 'cameras.json'}: cameras[{i}] is {c.width}x{c.height}, metadata says "
                             f"{res[0]}x{res[1]}")
    zpath = path / "data.zarr"
    try:
        root = zarr.open_group(zpath, mode="r")
    except FileNotFoundError:
        raise FileNotFoundError(f"{zpath}: missing Zarr store") from None
    names = set(root.array_keys())
    specs = array_specs(meta["frames"], len(cameras), res[0], res[1], "depth" in names, "parts" in names)
    arrays = {}
    for name, (shape, dtype) in specs.items():
        if name not in names:
            raise ValueError(f"{zpath}: missing array '{name}'")
        a = root[name]
        if tuple(a.shape) != shape:
            raise ValueError(f"{zpath}: array '{name}' has shape {tuple(a.shape)}, expected {shape}")
        if str(a.dtype) != dtype:
            raise ValueError(f"{zpath}: array '{name}' has dtype {a.dtype}, expected {dtype}")
        arrays[name] = a
    return Dataset(path, meta, cameras, arrays)


def load_dataset(path) -> Dataset:
    """Open and read every array into memory; poses and markers must be finite."""
    ds = open_dataset(path).load()
    layout.validate_poses(ds.poses, where=f"{ds.path / 'data.zarr'}: array 'poses'")
    for name in ("markers3d", "markers2d"):
        if not np.isfinite(ds.arrays[name]).all():
            raise ValueError(f"{ds.path / 'data.zarr'}: array '{name}' has non-finite values")
    return ds
