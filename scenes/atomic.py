"""The one place that writes files and folders so that no reader ever sees half of one, and reads
npz files (arrays plus a JSON header) validating before it allocates.

- :func:`atomic_file`, :func:`write_bytes`, :func:`write_text`, :func:`write_json`: a file is
  written to ``.NAME.tmp-HOST-PID`` beside it, then renamed over ``NAME``; such files of a dead
  process on this host (a killed writer) are removed by the next writer of ``NAME``.
- :func:`make_temp_dir`: the tool's temporary folders. Each holds a marker file
  (:data:`TEMP_MARKER`, JSON with the owning pid and host), and nothing without a marker is ever
  deleted: :func:`remove_temp` refuses. :func:`clean_stale` removes the temporaries of a dead owner
  (a killed run) beside an output and restores a folder a killed swap had moved away.
- :func:`replace_dir`: swap a finished temporary folder in for an output folder.
- :class:`DirLock`: an exclusive lock on an output path (``.NAME.lock`` beside it, flock); a second
  writer is refused with one line naming the holder's pid.
- :func:`save_npz` / :func:`load_npz`: an npz of named arrays and a JSON ``header`` (no pickle);
  loading checks every member's stored shape, dtype and size against limits before reading it, and
  turns a truncated or damaged container into one ValueError naming the file (and the array).
"""
from __future__ import annotations

import contextlib
import errno
import glob
import io
import json
import os
import shutil
import socket
import tempfile
import zipfile
import zlib
from pathlib import Path

import numpy as np

from scenes.jsonio import MAX_JSON_BYTES, parse_json

TEMP_MARKER = ".gidrmbo-temporary"  # file inside each of the tool's temporary folders
MAX_ARRAY_BYTES = 4 << 30  # 4 GiB: the largest array load_npz reads
_HOST = socket.gethostname()
_HOST_TAG = "".join(c if c.isalnum() else "_" for c in _HOST)[:32]  # the host in temporary file names


# --- files ------------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_file(path, suffix: str = ""):
    """Yield a temporary path beside ``path`` (``.NAME.tmp-PID`` + ``suffix``, e.g. ".png" for writers
    that pick the format by extension); renamed over ``path`` if the block succeeds, removed if not."""
    path = Path(path)
    _remove_dead_temp_files(path)
    tmp = path.with_name(f".{path.name}.tmp-{_HOST_TAG}-{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _remove_dead_temp_files(path: Path) -> None:
    """Remove ``.NAME.tmp-HOST-PID*`` files beside ``path`` left by dead processes of this host."""
    prefix = f".{path.name}.tmp-{_HOST_TAG}-"
    if not path.parent.is_dir():
        return
    for p in path.parent.glob(glob.escape(prefix) + "*"):
        digits = p.name[len(prefix):].split(".")[0]
        if digits.isdigit() and not owner_alive({"pid": int(digits), "host": _HOST}):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()


def write_bytes(path, data: bytes) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


def write_text(path, text: str) -> None:
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def write_json(path, obj, indent: int | None = 2) -> None:
    """``obj`` as JSON (NaN and Infinity refused: they are not JSON), atomically."""
    write_text(path, json.dumps(obj, indent=indent, allow_nan=False))


def sha256_file(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --- the tool's temporary folders --------------------------------------------------------------------
def make_temp_dir(parent, prefix: str, name: str | None = None) -> Path:
    """A new temporary folder in ``parent`` (``prefix`` + random, or exactly ``name``), marked as the
    tool's own with this process's pid."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    if name is None:
        path = Path(tempfile.mkdtemp(dir=parent, prefix=prefix))
        os.chmod(path, 0o755)
    else:
        path = parent / name
        path.mkdir()
    mark_temp(path)
    return path


def mark_temp(path) -> None:
    """(Re)mark ``path`` as a temporary of this process."""
    (Path(path) / TEMP_MARKER).write_text(json.dumps({"pid": os.getpid(), "host": _HOST}))


def temp_owner(path) -> dict | None:
    """The marker of a tool's temporary folder ({"pid", "host"}), None if ``path`` has none."""
    try:
        owner = json.loads((Path(path) / TEMP_MARKER).read_text())
    except (OSError, ValueError):
        return None
    return owner if isinstance(owner, dict) and isinstance(owner.get("pid"), int) else None


def owner_alive(owner: dict) -> bool:
    """Whether the process that made a temporary may still be running (another host: assume so)."""
    if owner.get("host") != _HOST:
        return True
    try:
        os.kill(owner["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_temp(path) -> None:
    """Delete one of the tool's temporary folders; refuses (FileExistsError) a folder without the marker."""
    path = Path(path)
    if not path.exists():
        return
    if temp_owner(path) is None:
        raise FileExistsError(f"{path}: not a gidrmbo temporary folder (no {TEMP_MARKER}); not deleting it")
    shutil.rmtree(path)


def stale_temps(out) -> list[Path]:
    """Temporary folders of ``out`` (``.NAME.*`` beside it) whose owner is dead."""
    out = Path(out)
    found = []
    if not out.parent.is_dir():
        return found
    for p in out.parent.glob(glob.escape(f".{out.name}.") + "*"):
        owner = temp_owner(p) if p.is_dir() else None
        if owner is not None and not owner_alive(owner):
            found.append(p)
    return sorted(found)


def clean_stale(out) -> list[str]:
    """Remove the temporaries a killed run left beside ``out``; a folder a killed swap had moved
    away (``.NAME.old-*/previous`` with ``out`` missing) is put back first. Returns one line per
    action, for the caller to report."""
    out = Path(out)
    done = []
    for p in stale_temps(out):
        owner = temp_owner(p)
        prev = p / "previous"
        if prev.exists() and not out.exists():
            os.replace(prev, out)
            done.append(f"restored {out} from {p}, left by killed process {owner['pid']}")
        remove_temp(p)
        done.append(f"removed {p}, left by killed process {owner['pid']}")
    return done


def replace_dir(tmp, out) -> Path:
    """Put the finished folder ``tmp`` at ``out``. An existing ``out`` is first moved into a marked
    temporary ``.NAME.old-*`` (so a kill at any point leaves either the old or the new folder at
    ``out``, and :func:`clean_stale` can finish the job), then deleted."""
    tmp, out = Path(tmp), Path(out)
    if out.exists():
        old = make_temp_dir(out.parent, f".{out.name}.old-")
        os.replace(out, old / "previous")
        os.replace(tmp, out)
        remove_temp(old)
    else:
        os.replace(tmp, out)
    with contextlib.suppress(FileNotFoundError):
        (out / TEMP_MARKER).unlink()
    return out


def unexpected_entries(path, expected) -> list[str]:
    """Names in folder ``path`` that are not in ``expected`` (what the tool itself writes there; a
    marker left by a swap killed just before its last step counts as the tool's own)."""
    return sorted(set(os.listdir(path)) - set(expected) - {TEMP_MARKER})


# --- locks ----------------------------------------------------------------------------------------
class DirLock:
    """An exclusive, non-blocking lock on writing ``out``: ``.NAME.lock`` beside it, held with flock
    (released by the kernel if the process dies; the file is removed on release).

        with DirLock(out):
            ...  # write out.partial, swap it in
    """

    def __init__(self, out):
        self.out = Path(out)
        self.path = self.out.with_name(f".{self.out.name}.lock")
        self._fd = None

    def acquire(self) -> "DirLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                holder = _read_pid(fd)
                os.close(fd)
                if e.errno in (errno.EAGAIN, errno.EACCES):
                    raise FileExistsError(f"{self.out}: another gidrmbo process{holder} is writing it; wait for it "
                                          f"to finish or choose another output") from None
                raise
            try:  # the holder before us may have removed the file after we opened it: then retry
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __del__(self):  # a writer dropped without closing (e.g. after an exception) frees its output
        self.release()

    def __enter__(self) -> "DirLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(fd) -> str:
    try:
        os.lseek(fd, 0, 0)
        text = os.read(fd, 32).decode().strip()
        return f" (pid {int(text)})" if text else ""
    except (OSError, ValueError):
        return ""


# --- npz with a JSON header ------------------------------------------------------------------------
def save_npz(path, header: dict, arrays: dict) -> None:
    """Write named arrays and a JSON ``header`` (a 0-d unicode array) to one compressed npz, atomically."""
    for name, a in arrays.items():
        if name == "header" or np.asarray(a).dtype.hasobject:
            raise ValueError(f"{path}: array {name!r} cannot be stored (reserved name or Python objects)")
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, header=np.array(json.dumps(header, allow_nan=False)), **arrays)


_DAMAGED = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError,
            KeyError, OverflowError)


def load_npz(path, what: str, max_bytes: int = MAX_ARRAY_BYTES, require_header: bool = True) -> tuple[dict, dict]:
    """(header, arrays) of an npz written by :func:`save_npz`; ``what`` names the kind of file in
    messages ("motion", "GIDRM model"). Every member's stored dtype, shape and size are checked
    (no Python objects, at most ``max_bytes``, exactly the bytes its header announces) before it is
    read; a missing, truncated or damaged file raises one line naming the file and the array.
    ``require_header=False`` accepts an npz without a header (then ``{}``)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such {what} file")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected a {what} .npz file")
    try:
        zf = zipfile.ZipFile(path)
    except _DAMAGED as e:
        raise ValueError(f"{path}: not a readable {what} npz (damaged or truncated zip: {_why(e)})") from None
    arrays = {}
    with zf:
        names = [i.filename for i in zf.infolist()]
        if "header.npy" not in names and require_header:
            raise ValueError(f"{path}: not a gidrmbo {what} npz (no 'header' array)")
        for info in zf.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            where = f"{path}: array '{name}'"
            if not info.filename.endswith(".npy") or name in arrays:
                raise ValueError(f"{where}: not a .npy member of a {what} npz")
            if info.file_size > max_bytes + 4096:
                raise ValueError(f"{where}: {info.file_size} bytes, more than the limit {max_bytes}")
            try:
                raw = zf.read(info)  # checks the CRC-32: a flipped byte is caught here
            except _DAMAGED as e:
                raise ValueError(f"{where} is damaged ({_why(e)})") from None
            arrays[name] = _parse_npy(raw, where, max_bytes)
    if "header" not in arrays:
        return {}, arrays
    header_arr = arrays.pop("header")
    if header_arr.shape != () or header_arr.dtype.kind != "U":
        raise ValueError(f"{path}: array 'header' must be one JSON string, got dtype {header_arr.dtype} "
                         f"shape {header_arr.shape}")
    text = str(header_arr)
    if len(text) > MAX_JSON_BYTES:
        raise ValueError(f"{path}: header of {len(text)} characters, more than the limit {MAX_JSON_BYTES}")
    header = parse_json(text, f"{path}: header")
    if not isinstance(header, dict):
        raise ValueError(f"{path}: header must be a JSON object, got {type(header).__name__}")
    return header, arrays


def _parse_npy(raw: bytes, where: str, max_bytes: int) -> np.ndarray:
    f = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=10000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=10000)
        else:
            raise ValueError(f"npy version {version}")
    except (ValueError, EOFError, OverflowError, TypeError, SyntaxError) as e:
        raise ValueError(f"{where}: not a readable .npy array ({_why(e)})") from None
    if dtype.hasobject:
        raise ValueError(f"{where}: holds Python objects (would need pickle); refused")
    if not all(isinstance(s, int) and s >= 0 for s in shape):
        raise ValueError(f"{where}: invalid shape {shape}")
    count = int(np.prod(shape, dtype=object))
    nbytes = count * dtype.itemsize
    if nbytes > max_bytes:
        raise ValueError(f"{where}: shape {shape} ({nbytes} bytes) is more than the limit {max_bytes}")
    data = raw[f.tell():]
    if len(data) != nbytes:
        raise ValueError(f"{where}: shape {shape} needs {nbytes} bytes, the file holds {len(data)} (truncated)")
    a = np.frombuffer(data, dtype=dtype, count=count) if count else np.zeros(0, dtype=dtype)
    a = a.reshape(shape[::-1]).transpose() if fortran else a.reshape(shape)
    return a.copy()


def _why(e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {text[:80]}" if text else type(e).__name__
