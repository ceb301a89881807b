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
        observed     (T, C)         bool     False: the camera saw nothing there (injected datasets)
        changed      (T, C, H, W)   bool     pixels that differ from the clean rendering (injected
                                             datasets, tools.inject)
      cameras.json    scenes.cameras.save_cameras format, C cameras at W x H
      metadata.json   format, version, layout version, software version, seed, command line,
                      subject, source, fps, frames, resolution, arrays, chunk, attributions
      checksums.json  sha256 of every file in data.zarr (chunks and array metadata), recorded
                      as each chunk is written (format version 2)

Writing goes to ``DIR.partial`` (marked as the tool's temporary, see scenes.atomic) under a lock
on ``DIR`` (a second writer is refused) and is swapped in for ``DIR`` when every chunk is written,
so a directory named ``DIR`` is always complete. ``DIR.partial/progress.json`` records the
finished frame ranges, their checksums and a fingerprint of the inputs: a later writer with the same
fingerprint resumes (skips finished chunks). Chunks are independent objects in the store, so
parallel writers can fill disjoint frame ranges; only the progress file needs one owner.
:class:`ChunkStore` (picklable, from :meth:`DatasetWriter.store`) writes chunks from another
process; the owner records them with :meth:`DatasetWriter.mark_done` (see tools.parallel).

Readers check every chunk: :func:`open_dataset` refuses a dataset with a missing chunk and the
arrays it returns compare each chunk with its checksum when it is first read (:class:`CheckedArray`),
so a damaged chunk is one line naming the array and frames, never zeros or garbage.
:func:`verify_dataset` (``gidrmbo verify``) checks every file at once.
"""
from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import atomic, layout
from scenes.cameras import Camera, cameras_to_json, load_cameras
from scenes.jsonio import integer, number, read_json
from scenes.motion import MAX_FPS, MAX_FRAMES, MIN_FPS

FORMAT = "gidrmbo-dataset"
FORMAT_VERSION = 2  # 2: checksums.json, every chunk stored (also the empty ones)
_MARKERS = len(layout.MARKERS)
CONTENTS = ("data.zarr", "metadata.json", "cameras.json", "checksums.json")  # what a dataset folder holds
MAX_SIDE_PX = 8192  # rendered image width / height
MAX_CHUNK_BYTES = 1 << 30  # 1 GiB: the largest chunk a reader decodes (chunk_frames x one frame)


def partial_path(out) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


def array_specs(n_frames: int, n_cameras: int, width: int, height: int, depth: bool, parts: bool,
                injected: bool = False) -> dict:
    """name -> (shape, dtype) of the dataset's arrays (``injected``: with ``observed`` and ``changed``)."""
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
    if injected:
        specs["observed"] = ((T, C), "bool")
        specs["changed"] = ((T, C, height, width), "bool")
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

    def chunk_keys(self, start: int, stop: int) -> list[str]:
        """Store keys (paths under ``root``) of the chunk files of frames [start, stop), every array."""
        i = start // self.chunk
        return [chunk_key(name, len(shape), i) for name, (shape, _) in self.specs.items()]

    def checksums(self, start: int, stop: int) -> dict:
        """key -> sha256 of the chunk files of frames [start, stop) as they are on disk now."""
        self.check_range(start, stop)
        return {k: atomic.sha256_file(Path(self.root) / k) for k in self.chunk_keys(start, stop)}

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
        with zarr.config.set({"array.write_empty_chunks": True}):  # every chunk is a file: none may go missing
            for name, a in checked.items():
                group[name][start:stop] = a


class DatasetWriter:
    """Creates (or resumes) ``DIR.partial`` and renames it to ``DIR`` in :meth:`commit`.

    ``metadata`` is stored as metadata.json (the writer adds format, arrays and chunking).
    ``key`` is the resume fingerprint (see :func:`fingerprint`): an existing ``DIR.partial`` with the
    same key is resumed, one with another key is discarded and started afresh. ``injected`` adds the
    ``observed`` and ``changed`` arrays (tools.inject).
    """

    def __init__(self, out, *, n_frames: int, cameras: list[Camera], metadata: dict, key: str,
                 depth: bool = False, parts: bool = False, chunk: int = 16, overwrite: bool = False,
                 injected: bool = False):
        self.out = Path(out)
        self.tmp = partial_path(self.out)
        if not 1 <= n_frames <= MAX_FRAMES:
            raise ValueError(f"frames: expected 1..{MAX_FRAMES} frames, got {n_frames}")
        if chunk < 1:
            raise ValueError(f"chunk: expected a positive number of frames per chunk, got {chunk}")
        w, h = cameras[0].resolution
        if any(c.resolution != (w, h) for c in cameras):
            raise ValueError("cameras: all cameras must share one resolution")
        self.notes: list[str] = []  # what was cleaned up or discarded, for the caller to report
        self.lock = atomic.DirLock(self.out).acquire()
        try:
            self._start(n_frames, cameras, metadata, key, depth, parts, chunk, overwrite, w, h, injected)
        except BaseException:
            self.lock.release()
            raise

    def _start(self, n_frames, cameras, metadata, key, depth, parts, chunk, overwrite, w, h, injected) -> None:
        import zarr

        self.notes += atomic.clean_stale(self.out)
        if self.out.exists() and not overwrite:
            raise FileExistsError(f"{self.out}: already exists (use --overwrite to replace it)")
        if self.out.exists():
            check_replaceable(self.out)
        self.n_frames, self.chunk, self.cameras = int(n_frames), int(chunk), list(cameras)
        self.specs = array_specs(self.n_frames, len(cameras), w, h, depth, parts, injected)
        self.key = key
        self.resumed = False
        progress = self._read_progress()
        if self.tmp.exists() and atomic.temp_owner(self.tmp) is None:
            raise FileExistsError(f"{self.tmp}: exists and is not an unfinished gidrmbo dataset (no "
                                  f"{atomic.TEMP_MARKER}); move it away")
        if progress is not None and progress.get("key") == key:
            self.done = {tuple(r) for r in progress.get("done", [])}
            self.sums = dict(progress.get("checksums", {}))
            self.resumed = True
            atomic.mark_temp(self.tmp)
            self.root = zarr.open_group(self.tmp / "data.zarr", mode="r+")
        else:
            if self.tmp.exists():
                atomic.remove_temp(self.tmp)
                self.notes.append(f"discarded {self.tmp}: an unfinished dataset of other inputs")
            atomic.make_temp_dir(self.out.parent, "", name=self.tmp.name)
            self.done, self.sums = set(), {}
            self.root = zarr.open_group(self.tmp / "data.zarr", mode="w", zarr_format=3)
            for name, (shape, dtype) in self.specs.items():
                chunks = (min(self.chunk, self.n_frames),) + shape[1:]
                self.root.create_array(name, shape=shape, chunks=chunks, dtype=dtype,
                                       compressors=_compressor(dtype), fill_value=0,
                                       dimension_names=_DIMS[name])
            atomic.write_text(self.tmp / "cameras.json", cameras_to_json(self.cameras))
            meta = dict(metadata)
            meta.update({"format": FORMAT, "format_version": FORMAT_VERSION, "frames": self.n_frames,
                         "cameras": len(cameras), "resolution": [w, h], "chunk_frames": self.chunk,
                         "arrays": {n: {"shape": list(s), "dtype": d} for n, (s, d) in self.specs.items()}})
            meta.setdefault("layout_version", layout.LAYOUT_VERSION)
            atomic.write_json(self.tmp / "metadata.json", meta)
            self._write_progress()

    def _read_progress(self):
        try:
            progress = read_json(self.tmp / "progress.json", "missing")
        except (OSError, ValueError):
            return None
        return progress if isinstance(progress, dict) and isinstance(progress.get("checksums", {}), dict) else None

    def _write_progress(self) -> None:
        atomic.write_json(self.tmp / "progress.json", {"key": self.key, "done": sorted(self.done),
                                                       "checksums": self.sums})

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
        :meth:`ChunkStore.write`) in progress.json, with the checksums of its files."""
        self.sums.update(self.store().checksums(start, stop))
        self.done.add((start, stop))
        self._write_progress()

    def commit(self) -> Path:
        """Write checksums.json and swap ``DIR.partial`` in for ``DIR`` (replacing an existing
        dataset) once every chunk is done; releases the lock."""
        if self.pending():
            raise RuntimeError(f"{self.tmp}: {len(self.pending())} chunks still missing; cannot commit")
        store = self.tmp / "data.zarr"
        files = dict(self.sums)
        for p in store.rglob("zarr.json"):
            files[p.relative_to(store).as_posix()] = atomic.sha256_file(p)
        atomic.write_json(self.tmp / "checksums.json", {"format": "gidrmbo-checksums", "algorithm": "sha256",
                                                        "files": dict(sorted(files.items()))})
        (self.tmp / "progress.json").unlink()
        try:
            atomic.replace_dir(self.tmp, self.out)
        finally:
            self.close()
        return self.out

    def abort(self) -> None:
        """Remove ``DIR.partial`` and release the lock."""
        try:
            atomic.remove_temp(self.tmp)
        finally:
            self.close()

    def close(self) -> None:
        """Release the lock on ``DIR`` (``DIR.partial`` is kept for a later writer to resume)."""
        self.lock.release()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_DIMS = {"poses": ("frame", "dof"), "markers3d": ("frame", "marker", "xyz"),
         "markers2d": ("frame", "camera", "marker", "uv"),
         "silhouettes": ("frame", "camera", "v", "u"), "depth": ("frame", "camera", "v", "u"),
         "parts": ("frame", "camera", "v", "u"), "observed": ("frame", "camera"),
         "changed": ("frame", "camera", "v", "u")}


def chunk_key(name: str, ndim: int, i: int) -> str:
    """Store key of chunk ``i`` (frames [i * chunk, (i + 1) * chunk)) of array ``name``."""
    return "/".join([name, "c", str(i)] + ["0"] * (ndim - 1))


def _is_dataset_dir(path: Path) -> bool:
    try:
        return json.loads((path / "metadata.json").read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def check_replaceable(out: Path) -> None:
    """Refuse (FileExistsError) to replace ``out`` unless it is a gidrmbo dataset holding nothing
    the tool did not write."""
    if not out.is_dir() or not _is_dataset_dir(out):
        raise FileExistsError(f"{out}: exists and is not a gidrmbo dataset; refusing to replace it")
    extra = atomic.unexpected_entries(out, CONTENTS)
    if extra:
        raise FileExistsError(f"{out}: holds files gidrmbo did not write ({', '.join(extra[:3])}); "
                              f"refusing to replace it")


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
        if name in ("depth", "parts", "observed", "changed"):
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
_ALWAYS_STORED = ("poses", "markers3d", "markers2d")  # never all zero: stored even by format version 1
_CHECKED_AT_OPEN = ("poses", "markers3d", "markers2d")  # small: every chunk compared at open


class CheckedArray:
    """A dataset's Zarr array whose chunks are compared with their recorded checksums the first time
    they are read; a chunk that is missing, differs or cannot be decoded raises one ValueError
    naming the array and its frames. Index it like numpy (``a[10:20]``, ``a[:]``)."""

    def __init__(self, array, name: str, zpath: Path, checksums: dict | None, dataset: Path):
        self.array, self.name, self.zpath, self.checksums, self.dataset = array, name, zpath, checksums, dataset
        self.chunk = int(array.chunks[0])
        self._verified: set[int] = set()

    shape = property(lambda self: tuple(self.array.shape))
    dtype = property(lambda self: self.array.dtype)
    ndim = property(lambda self: self.array.ndim)
    chunks = property(lambda self: self.array.chunks)

    def __len__(self) -> int:
        return self.shape[0]

    def _where(self, i: int) -> str:
        a, b = i * self.chunk, min((i + 1) * self.chunk, self.shape[0])
        return f"{self.zpath}: array '{self.name}' chunk {i} (frames {a}:{b})"

    def verify_chunk(self, i: int) -> None:
        """Check chunk ``i`` against its checksum (once); ValueError if it is missing or differs."""
        if i in self._verified:
            return
        key = chunk_key(self.name, self.ndim, i)
        f = self.zpath / key
        if not f.is_file():
            raise ValueError(f"{self._where(i)} is missing; run `gidrmbo verify {self.dataset}`")
        if self.checksums is not None:
            want = self.checksums.get(key)
            if want is None:
                raise ValueError(f"{self._where(i)} has no recorded checksum; run `gidrmbo verify {self.dataset}`")
            if atomic.sha256_file(f) != want:
                raise ValueError(f"{self._where(i)} does not match its checksum (damaged or changed); "
                                 f"run `gidrmbo verify {self.dataset}`")
        self._verified.add(i)

    def _chunks_of(self, key) -> range:
        first = key[0] if isinstance(key, tuple) and key else key
        n = self.shape[0]
        if isinstance(first, (int, np.integer)):
            j = int(first) + n if first < 0 else int(first)
            return range(j // self.chunk, j // self.chunk + 1) if 0 <= j < n else range(0)
        if isinstance(first, slice):
            start, stop, step = first.indices(n)
            rows = range(start, stop, step)
            if not len(rows):
                return range(0)
            lo, hi = min(rows[0], rows[-1]), max(rows[0], rows[-1])
            return range(lo // self.chunk, hi // self.chunk + 1)
        return range(-(-n // self.chunk))  # anything else: every chunk

    def __getitem__(self, key):
        chunks = self._chunks_of(key)
        for i in chunks:
            self.verify_chunk(i)
        try:
            return self.array[key]
        except (RuntimeError, ValueError, OSError) as e:  # blosc / zstd: a chunk that is not what was written
            first = chunks[0] if len(chunks) else 0
            raise ValueError(f"{self._where(first)}: cannot be decoded ({type(e).__name__}); "
                             f"run `gidrmbo verify {self.dataset}`") from None

    def __array__(self, dtype=None, copy=None):
        a = self[...]
        return a if dtype is None else a.astype(dtype)


def _read_meta(path: Path) -> dict:
    """metadata.json of dataset ``path``, every field checked (one line naming the file and field)."""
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
        raise ValueError(f"{mpath}: field 'format' must be {FORMAT!r}, got {meta['format']!r}"[:300])
    integer(meta, "format_version", str(mpath), 1, FORMAT_VERSION)
    if meta["layout_version"].split(".")[0] != layout.LAYOUT_VERSION.split(".")[0]:
        raise ValueError(f"{mpath}: field 'layout_version' is {meta['layout_version'][:40]}, incompatible with "
                         f"{layout.LAYOUT_VERSION}")
    integer(meta, "frames", str(mpath), 1, MAX_FRAMES)
    number(meta, "fps", str(mpath), MIN_FPS, MAX_FPS)
    integer(meta, "chunk_frames", str(mpath), 1, MAX_FRAMES)
    if len(meta["subject"]) > 64:
        raise ValueError(f"{mpath}: field 'subject' is longer than 64 characters")
    res = meta["resolution"]
    if len(res) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_SIDE_PX
                                for v in res):
        raise ValueError(f"{mpath}: field 'resolution' must be [width, height] in 1..{MAX_SIDE_PX} px")
    return meta


def _read_checksums(path: Path) -> dict:
    cpath = path / "checksums.json"
    doc = read_json(cpath, "missing (every gidrmbo dataset of format version 2 has one)")
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, dict) or not all(isinstance(v, str) and len(v) == 64 for v in files.values()):
        raise ValueError(f"{cpath}: field 'files' must map store keys to sha256 hex digests")
    return files


def open_dataset(path) -> Dataset:
    """Open a dataset lazily (nothing loaded): validates files, fields, shapes, dtypes and chunking,
    refuses a missing chunk, and compares the poses' and markers' chunks with their checksums; the
    image arrays are checked chunk by chunk as they are read (:class:`CheckedArray`)."""
    import zarr

    path = Path(path)
    if not path.is_dir():
        hint = f" (an unfinished one is at {partial_path(path)}; rerun generate to resume)" \
            if partial_path(path).exists() else ""
        raise FileNotFoundError(f"{path}: no such dataset directory{hint}")
    meta = _read_meta(path)
    res = meta["resolution"]
    cameras = load_cameras(path / "cameras.json")
    for i, c in enumerate(cameras):
        if c.resolution != tuple(res):
            raise ValueError(f"{path / 'cameras.json'}: cameras[{i}] is {c.width}x{c.height}, metadata says "
                             f"{res[0]}x{res[1]}")
    checksums = _read_checksums(path) if meta["format_version"] >= 2 else None
    zpath = path / "data.zarr"
    if not (zpath / "zarr.json").is_file():
        raise FileNotFoundError(f"{zpath}: missing Zarr store")
    if checksums is not None and checksums.get("zarr.json") != atomic.sha256_file(zpath / "zarr.json"):
        raise ValueError(f"{zpath / 'zarr.json'}: the Zarr group's metadata does not match its checksum (changed)")
    names = set()
    for p in sorted(zpath.glob("*/zarr.json")):
        read_json(p, "missing")  # bounded, one line if damaged
        names.add(p.parent.name)
    try:
        root = zarr.open_group(zpath, mode="r")
    except (ValueError, TypeError, KeyError, AttributeError, NotImplementedError, RuntimeError) as e:
        raise ValueError(f"{zpath / 'zarr.json'}: not a readable Zarr group ({type(e).__name__})") from None
    specs = array_specs(meta["frames"], len(cameras), res[0], res[1], "depth" in names, "parts" in names,
                        "observed" in names or "changed" in names)
    chunk = meta["chunk_frames"]
    arrays = {}
    for name, (shape, dtype) in specs.items():
        apath = zpath / name / "zarr.json"
        if name not in names:
            raise ValueError(f"{zpath}: missing array '{name}'")
        try:
            a = root[name]
            a_shape, a_dtype, a_chunks = tuple(a.shape), str(a.dtype), tuple(a.chunks)
        except (ValueError, TypeError, KeyError, AttributeError, NotImplementedError, RuntimeError) as e:
            raise ValueError(f"{apath}: array '{name}' metadata is not readable ({type(e).__name__})") from None
        if a_shape != shape:
            raise ValueError(f"{zpath}: array '{name}' has shape {a_shape}, expected {shape} (from metadata fields "
                             f"'frames' {meta['frames']}, 'resolution' {res} and {len(cameras)} cameras)")
        if a_dtype != dtype:
            raise ValueError(f"{zpath}: array '{name}' has dtype {a_dtype}, expected {dtype}")
        want_chunks = (min(chunk, shape[0]),) + shape[1:]
        chunk_bytes = int(np.prod(want_chunks, dtype=object)) * np.dtype(dtype).itemsize
        if chunk_bytes > MAX_CHUNK_BYTES:
            raise ValueError(f"{path / 'metadata.json'}: field 'chunk_frames' {chunk} makes chunks of array '{name}' "
                             f"{chunk_bytes} bytes, more than the limit {MAX_CHUNK_BYTES}")
        if a_chunks != want_chunks:
            raise ValueError(f"{apath}: array '{name}' has chunks {a_chunks}, expected {want_chunks} "
                             f"(metadata field 'chunk_frames' is {chunk})")
        if checksums is not None and checksums.get(f"{name}/zarr.json") != atomic.sha256_file(apath):
            raise ValueError(f"{apath}: array '{name}' metadata does not match its checksum (changed); "
                             f"run `gidrmbo verify {path}`")
        checked = CheckedArray(a, name, zpath, checksums, path)
        if checksums is not None or name in _ALWAYS_STORED:
            for i in range(-(-shape[0] // want_chunks[0])):
                if not (zpath / chunk_key(name, len(shape), i)).is_file():
                    checked.verify_chunk(i)  # raises: missing
        if name in _CHECKED_AT_OPEN:  # small arrays: every chunk compared and decoded, values finite
            step = want_chunks[0]
            for i in range(-(-shape[0] // step)):
                values = checked[i * step:(i + 1) * step]
                if not np.isfinite(values).all():
                    j = int(np.argwhere(~np.isfinite(values))[0][0]) + i * step
                    raise ValueError(f"{zpath}: array '{name}' has a non-finite value at frame {j}")
        arrays[name] = checked
    return Dataset(path, meta, cameras, arrays)


def load_dataset(path) -> Dataset:
    """Open (every check of :func:`open_dataset`) and read every array into memory."""
    return open_dataset(path).load()


def verify_dataset(path) -> tuple[int, list[str], bool]:
    """Check every file of dataset ``path``: each chunk of each array present, matching the checksum
    recorded when it was written, and decodable. Returns (files checked, one line per problem,
    whether checksums were recorded: datasets of format version 1 have none, their chunks are only
    decoded)."""
    path = Path(path)
    meta = _read_meta(path)  # a folder that is not a dataset at all: one ValueError
    problems: list[str] = []
    zpath = path / "data.zarr"
    sums = None
    if meta["format_version"] >= 2:
        try:
            sums = _read_checksums(path)
        except (ValueError, FileNotFoundError) as e:
            problems.append(str(e))
    checked = 0
    if sums is not None:
        for key, want in sums.items():
            f = zpath / key
            checked += 1
            if not f.is_file():
                problems.append(f"{f}: missing")
            elif atomic.sha256_file(f) != want:
                problems.append(f"{f}: does not match its checksum (damaged or changed)")
    try:
        ds = open_dataset(path)
    except (ValueError, FileNotFoundError) as e:
        if not problems:
            problems.append(str(e))
        return checked, problems, sums is not None
    for name, arr in ds.arrays.items():
        n_chunks = -(-arr.shape[0] // arr.chunk)
        for i in range(n_chunks):
            key = chunk_key(name, arr.ndim, i)
            if sums is not None and key not in sums:
                problems.append(f"{zpath / key}: array '{name}' chunk {i} has no recorded checksum")
                continue
            if any(str(zpath / key) in p for p in problems):
                continue
            if sums is None:
                checked += 1
            try:
                arr[i * arr.chunk:(i + 1) * arr.chunk]
            except ValueError as e:
                problems.append(str(e).split("; run")[0])
    return checked, problems, sums is not None


def report_start(writer: DatasetWriter) -> None:
    """Tell on stderr what the writer cleaned up and how much of a resumed dataset is done."""
    for note in writer.notes:
        print(f"generate: {note}", file=sys.stderr)
    done = writer.n_frames - sum(b - a for a, b in writer.pending())
    if writer.resumed and done:
        print(f"resuming {writer.tmp}: {done} of {writer.n_frames} frames already written", file=sys.stderr)
