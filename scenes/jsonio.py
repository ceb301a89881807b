"""Reading the project's JSON (cameras, dataset metadata, runs, DeepMimic clips, npz headers) with
one-line errors.

Everything read is bounded before it is parsed: at most :data:`MAX_JSON_BYTES` bytes and
:data:`MAX_DEPTH` levels of nesting. NaN and Infinity (not JSON, though Python writes them) parse as
floats, for the field checks to refuse with the field's name: :func:`number` and :func:`integer`
check one field of a parsed object against a range.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

MAX_JSON_BYTES = 16 << 20  # 16 MiB: the largest JSON file or npz header read
MAX_DEPTH = 64  # levels of nested lists / objects
_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def _depth(text: str) -> int:
    """Deepest nesting of [ and { in JSON text (strings ignored)."""
    bare = _STRINGS.sub('""', text).encode("utf-8", "replace")
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.zeros(len(b), dtype=np.int64)
    step[(b == ord("[")) | (b == ord("{"))] = 1
    step[(b == ord("]")) | (b == ord("}"))] = -1
    return int(np.cumsum(step).max()) if len(b) else 0


def parse_json(text: str, where: str):
    """The parsed content of JSON ``text``; ValueError ``"{where}: ..."`` on anything malformed,
    larger than :data:`MAX_JSON_BYTES` or nested deeper than :data:`MAX_DEPTH` (checked before
    parsing), also for numbers too long to convert."""
    if len(text) > MAX_JSON_BYTES:
        raise ValueError(f"{where}: JSON of {len(text)} characters, more than the limit {MAX_JSON_BYTES}")
    if _depth(text) > MAX_DEPTH:
        raise ValueError(f"{where}: not valid JSON (arrays or objects nested too deeply)")  # > MAX_DEPTH
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except (ValueError, RecursionError) as e:  # e.g. an integer of more than 4300 digits
        raise ValueError(f"{where}: not valid JSON ({str(e).splitlines()[0][:80]})") from None


def read_json(path, missing: str):
    """The parsed content of ``path``; a missing file raises FileNotFoundError ``"{path}: {missing}"``,
    bad, oversized or too deeply nested JSON a ValueError naming the file and the problem."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise ValueError(f"{path}: {size} bytes, more than the limit {MAX_JSON_BYTES} for a JSON file")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {missing}") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, expected a JSON file") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (byte {e.start} is not UTF-8)") from None
    return parse_json(text, str(path))


def number(obj: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf,
           lo_open: bool = False) -> float:
    """Field ``key`` of ``obj`` as a finite float in [lo, hi] (``lo_open``: (lo, hi]); ValueError
    ``"{where}: field 'key' ..."`` naming the expected range otherwise."""
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if key not in obj:
        raise ValueError(f"{where}: missing field '{key}' (a number in {rng})")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: field '{key}' must be a number in {rng}, got {_short(v)}")
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f) or f < lo or f > hi or (lo_open and f == lo):
        raise ValueError(f"{where}: field '{key}' must be a number in {rng}, got {_short(v)}")
    return f


def integer(obj: dict, key: str, where: str, lo: int, hi: int) -> int:
    """Field ``key`` of ``obj`` as an int in [lo, hi] (a float with an integral value is accepted)."""
    if key not in obj:
        raise ValueError(f"{where}: missing field '{key}' (an integer in [{lo}, {hi}])")
    v = obj[key]
    ok = not isinstance(v, bool) and (isinstance(v, int) or (isinstance(v, float) and math.isfinite(v)
                                                             and v == int(v)))
    if not ok or not lo <= v <= hi:
        raise ValueError(f"{where}: field '{key}' must be an integer in [{lo}, {hi}], got {_short(v)}")
    return int(v)


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."
