"""Fuzz family ``run``: damaged run folders (run.json and estimates.npz of `gidrmbo estimate`)
read by ``gidrmbo report RUN --out DIR``."""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Iterator

import numpy as np

from tools.fuzz import Case, cases_dir, dataset_dir, mutate

FAMILY = "run"


def seed_run(workdir: Path) -> Path:
    """A valid run: the particle filter (10 particles, CPU scorer) over frames 0:4 of the dataset
    family's seed dataset; made once per workdir."""
    path = Path(workdir) / "seed_run"
    if not path.exists():
        from tools.experiments import run_estimation

        run_estimation(dataset_dir.seed_dir(workdir), path, tracker="pf", frames="0:4", backend="cpu", budget=10,
                       progress=False)
    return path


_BAD = {
    "format": ["\"gidrmbo-dataset\"", "null", "1"],
    "version": ["2", "\"1\"", "0", "1.5"],
    "settings": ["[]", "null", "\"pf\""],
    "errors_mm": ["[]", "[0, 1, 2]", "[0, NaN, 1, 2]", "[0, -1, 1, 2]", "[0, \"1\", 1, 2]", "\"0 1 2 3\"",
                  "[0, 1e400, 1, 2]", "[0, 1, 2, 3, 4]"],
    "evaluations": ["[0, 10.5, 10, 10]", "[0, -10, 10, 10]", "[0, 10]", "null", "[0, true, 10, 10]"],
    "summary": ["[]", "null"],
    "evaluations_per_frame": ["-1", "NaN", "\"10\"", "null"],
    "seconds": ["-1", "Infinity", "\"1\""],
    "seconds_per_frame": ["-0.5", "NaN"],
}
_SETTINGS_BAD = {
    "dataset": ["\"/no/such/dataset\"", "null", "3", "\"\""],
    "tracker": ["null", "[]", "\"\""],
    "backend": ["null", "5"],
    "frames": ["[3, 1]", "[0]", "\"0:4\"", "[-1, 3]", "[0, 4.5]", "[0, 1000000]", "null", "[4, 8]"],
}
_SUMMARY_BAD = {"mean_mm": ["NaN", "-1", "\"5\"", "null"], "std_mm": ["-2", "Infinity"], "max_mm": ["null", "1e400"]}


def _set(text: str, path: list, value_json: str) -> str:
    """JSON ``text`` with the field at ``path`` (keys) replaced by raw JSON ``value_json``."""
    doc = json.loads(text)
    marker = "\u0000MARK\u0000"
    target = doc
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = marker
    return json.dumps(doc).replace(json.dumps(marker), value_json)


def _run_json(rng, text: str) -> tuple[str, str, str | None]:
    k = int(rng.integers(0, 5))
    if k == 0:
        key = sorted(_BAD)[int(rng.integers(len(_BAD)))]
        v = _BAD[key][int(rng.integers(len(_BAD[key])))]
        return f"{key} = {v[:20]}", _set(text, [key], v), key
    if k == 1:
        key = sorted(_SETTINGS_BAD)[int(rng.integers(len(_SETTINGS_BAD)))]
        v = _SETTINGS_BAD[key][int(rng.integers(len(_SETTINGS_BAD[key])))]
        return f"settings.{key} = {v[:20]}", _set(text, ["settings", key], v), key
    if k == 2:
        key = sorted(_SUMMARY_BAD)[int(rng.integers(len(_SUMMARY_BAD)))]
        v = _SUMMARY_BAD[key][int(rng.integers(len(_SUMMARY_BAD[key])))]
        return f"summary.{key} = {v[:20]}", _set(text, ["summary", key], v), key
    if k == 3:
        doc = json.loads(text)
        key = ["format", "settings", "errors_mm", "evaluations", "summary", "seconds"][int(rng.integers(6))]
        del doc[key]
        return f"no field {key}", json.dumps(doc), key
    return mutate.damaged_json(rng, text, "run.json")


def _estimates(rng, est: np.ndarray, truth: np.ndarray, path: Path) -> tuple[str, str | None]:
    """Write an invalid estimates.npz at ``path``; (label, field)."""
    key = ["estimates", "truth"][int(rng.integers(2))]
    arrays = {"estimates": est, "truth": truth}
    header = json.dumps({"format": "gidrmbo-run-estimates"})
    k = int(rng.integers(0, 7))
    if k == 0:
        a = arrays[key].copy()
        a[int(rng.integers(len(a))), int(rng.integers(40))] = np.nan
        arrays[key], label = a, f"{key}: NaN"
    elif k == 1:
        arrays[key], label = arrays[key][:-1], f"{key}: one frame short"
    elif k == 2:
        arrays[key], label = arrays[key][:, :39], f"{key}: 39 columns"
    elif k == 3:
        arrays[key], label = arrays[key].astype(str), f"{key}: strings"
    elif k == 4:
        del arrays[key]
        label = f"no array {key}"
    elif k == 5:
        arrays[key] = mutate.npy_bytes(descr="<f8", shape=(10**9, 40), payload=est.tobytes())
        label = f"{key}: header claims 10**9 frames"
    else:
        mutate.write_npz(path, {"header": header, **arrays})
        label = f"estimates.npz truncated to {mutate.truncate(path, rng)} bytes"
        return label, None
    mutate.write_npz(path, {"header": header, **arrays})
    return label, key


def cases(rng: np.random.Generator, workdir: Path, n: int) -> Iterator[Case]:
    seed = seed_run(workdir)
    text = (seed / "run.json").read_text()
    members = mutate.read_npz_members(seed / "estimates.npz")
    for i in range(n):
        d = cases_dir(workdir, i)
        run, out = d / "run", d / "report"
        shutil.copytree(seed, run)
        k = int(rng.integers(0, 4))
        if k in (0, 1):
            label, new, field = _run_json(rng, text)
            (run / "run.json").write_text(new)
        elif k == 2:
            label, field = _estimates(rng, members["estimates"], members["truth"], run / "estimates.npz")
        else:
            gone = ["run.json", "estimates.npz"][int(rng.integers(2))]
            (run / gone).unlink()
            label, field = f"{gone} removed", gone.split(".")[0]
        yield Case(label, ["report", str(run), "--out", str(out)], run, out, field, d)
