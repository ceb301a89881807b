"""Reading the project's JSON files (cameras, dataset metadata, runs) with one-line errors."""
from __future__ import annotations

import json
from pathlib import Path


def read_json(path, missing: str):
    """The parsed content of ``path``; a missing file raises FileNotFoundError ``"{path}: {missing}"``,
    bad JSON a ValueError naming the file, the problem and its line."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {missing}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
