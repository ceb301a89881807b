"""Reading the project's JSON files (cameras, dataset metadata, runs, DeepMimic clips) with one-line
errors."""
from __future__ import annotations

import json
from pathlib import Path


def parse_json(text: str, where: str):
    """The parsed content of JSON ``text``; ValueError ``"{where}: not valid JSON (...)"`` naming the
    problem and its line, also for nesting deeper than Python's recursion limit and for numbers too
    long to convert."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except RecursionError:
        raise ValueError(f"{where}: not valid JSON (arrays or objects nested too deeply)") from None
    except ValueError as e:  # e.g. an integer literal longer than int_max_str_digits
        raise ValueError(f"{where}: not valid JSON ({str(e).splitlines()[0]})") from None


def read_json(path, missing: str):
    """The parsed content of ``path``; a missing file raises FileNotFoundError ``"{path}: {missing}"``,
    bad JSON a ValueError naming the file, the problem and its line (see :func:`parse_json`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {missing}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (byte {e.start} is not UTF-8)") from None
    return parse_json(text, str(path))
