"""Mutations the families share: damaged bytes, npz members with forged headers, bad JSON values.

Every function here makes an input that is invalid for certain (no mutation may leave a valid
file by chance, or the fuzzer would count a correct accept as a silent one).
"""
from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np


def truncate(path: Path, rng: np.random.Generator) -> int:
    """Cut ``path`` to a random length in [0, size); returns the new length (bytes)."""
    data = Path(path).read_bytes()
    n = int(rng.integers(0, len(data)))
    Path(path).write_bytes(data[:n])
    return n


def member_data_range(path: Path, member: str) -> tuple[int, int]:
    """[start, stop) byte offsets of a zip member's compressed data in the file."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    with open(path, "rb") as f:
        f.seek(info.header_offset + 26)
        name_len, extra_len = np.frombuffer(f.read(4), dtype="<u2")
    start = info.header_offset + 30 + int(name_len) + int(extra_len)
    return start, start + info.compress_size


def flip_member_byte(path: Path, member: str, rng: np.random.Generator) -> int:
    """XOR one byte of ``member``'s compressed data with a random non-zero value, such that the member
    no longer decompresses to its old content (a flip in the unused bits after the deflate stream's
    last code would change nothing: such a byte is drawn again); returns the byte's offset."""
    start, stop = member_data_range(path, member)
    with zipfile.ZipFile(path) as z:
        before = z.read(member)
    original = Path(path).read_bytes()
    while True:
        data = bytearray(original)
        i = int(rng.integers(start, stop))
        data[i] ^= int(rng.integers(1, 256))
        Path(path).write_bytes(bytes(data))
        try:
            with zipfile.ZipFile(path) as z:
                same = z.read(member) == before
        except Exception:  # noqa: BLE001 - any failure to read it back means the flip changed it
            same = False
        if not same:
            return i


def damaged_npz(seed: Path, path: Path, fields: list[str], flip: bool, rng: np.random.Generator
                ) -> tuple[str, str | None]:
    """A copy of the npz ``seed`` at ``path``, damaged as a container: truncated, or (``flip``) one
    byte flipped in the data of a member picked from ``fields``. Returns (label, damaged field or None)."""
    path.write_bytes(seed.read_bytes())
    if not flip:
        return f"truncated to {truncate(path, rng)} bytes", None
    field = fields[int(rng.integers(len(fields)))]
    return f"byte {flip_member_byte(path, field + '.npy', rng)} of {field} flipped", field


def npy_bytes(array: np.ndarray | None = None, *, descr: str | None = None, shape: tuple | None = None,
              payload: bytes | None = None) -> bytes:
    """A .npy file: of ``array``, or a forged header (``descr``, ``shape``) followed by ``payload``
    (e.g. a shape that claims far more data than there is)."""
    if array is not None:
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.asarray(array), allow_pickle=True)
        return buf.getvalue()
    header = {"descr": descr, "fortran_order": False, "shape": tuple(shape)}
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue() + (payload or b"")


def write_npz(path: Path, members: dict) -> None:
    """An npz (deflated zip) whose members are name -> array, str (a 0-d unicode array, like a JSON
    header) or raw .npy bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, v in members.items():
            if isinstance(v, bytes):
                data = v
            elif isinstance(v, str):
                data = npy_bytes(np.array(v))
            else:
                data = npy_bytes(np.asarray(v))
            z.writestr(name + ".npy", data)


def read_npz_members(path: Path) -> dict:
    """name -> array of a valid npz (the seed file; no pickle)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# JSON values that are never a valid number of the named kind, as JSON text
BAD_POSITIVE_NUMBERS = ["0", "-1", "-1e-9", "NaN", "Infinity", "-Infinity", "1e400", "1" + "0" * 400, "\"30\"",
                        "null", "true", "[]", "{}", "\"\""]
BAD_OBJECTS = ["[]", "1", "\"text\"", "null", "true"]


def deep_json(depth: int, rng: np.random.Generator) -> str:
    """JSON nested ``depth`` levels deep (lists or objects)."""
    if rng.random() < 0.5:
        return "[" * depth + "]" * depth
    return "{\"a\":" * depth + "1" + "}" * depth


def garbage(rng: np.random.Generator, n_max: int = 4096) -> bytes:
    """Random bytes that are not a zip (do not start with 'PK') nor JSON nor BVH."""
    data = bytearray(rng.integers(0, 256, size=int(rng.integers(0, n_max))).astype(np.uint8).tobytes())
    if data[:1] in (b"P", b"{", b"[", b" ", b"H", b"h"):
        data[0] = 0
    return bytes(data)


def json_replace(text: str, key: str, value_json: str) -> str:
    """``text`` (a JSON object) with field ``key`` set to the JSON text ``value_json`` (may be a
    value Python's json would not write, e.g. 1e400 or a 400-digit integer)."""
    obj = json.loads(text)
    marker = "\u0000MARK\u0000"
    obj[key] = marker
    return json.dumps(obj).replace(json.dumps(marker), value_json)


def pick(rng: np.random.Generator, items):
    """One of ``items``, uniformly."""
    items = list(items)
    return items[int(rng.integers(len(items)))]


def damaged_json(rng: np.random.Generator, text: str, name: str) -> tuple[str, str, str]:
    """(label, text, field ``name``) of JSON file ``name`` cut short or replaced by deep nesting."""
    if rng.random() < 0.5:
        cut = int(rng.integers(0, len(text)))
        return f"{name} truncated to {cut}", text[:cut], name
    depth = int(rng.integers(100, 50000))
    return f"{name} nested {depth} deep", deep_json(depth, rng), name
