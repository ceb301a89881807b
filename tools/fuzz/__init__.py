"""A fuzzer for the CLI's loaders: malformed inputs in, one outcome per input out.

Each *family* (a module ``tools/fuzz/<family>.py`` with ``FAMILY = "name"`` and
``cases(rng, workdir, n) -> Iterator[Case]``) makes ``n`` malformed inputs from a valid seed file
and says which ``gidrmbo`` command line reads each one. The runner calls :func:`tools.cli.main` on
every case in this process, under a time limit, and classifies what happened:

    clean          exit 2, one line on stderr that names the input file (and the case's field)
    unclear        exit 2 (or another non-zero code) but several lines, or the file / field unnamed
    traceback      an exception escaped main (MemoryError included)
    silent_accept  exit 0 on an input that is invalid
    hang           still running after the time limit
    leftover       the command failed cleanly but left something in the case's directory (or --out)
    lost           a file that existed before the command is gone or changed afterwards

A case lives in its own fresh directory (``Case.root``, default the input's parent); the runner
compares that directory's listing before and after, then removes it. Run it with
``python -m tools.fuzz --n 1000 [--family F] [--json]``.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import io
import os
import pkgutil
import shutil
import signal
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

OUTCOMES = ("clean", "unclear", "traceback", "silent_accept", "hang", "leftover", "lost")
TIME_LIMIT_S = 20.0  # default wall-clock limit of one case (s)


@dataclass(frozen=True)
class Case:
    """One malformed input and the command line that reads it.

    ``label`` says what was broken (e.g. ``"header.fps = -1"``), ``argv`` is the gidrmbo command
    line without the program name, ``path`` the malformed file or folder, ``out`` an output that must
    not exist afterwards (None: the command writes nothing), ``field`` a word the error line must
    contain besides the file name (None: naming the file is enough, e.g. for a truncated container),
    ``root`` the case's own directory (default ``path.parent``).
    """

    label: str
    argv: list
    path: Path
    out: Path | None = None
    field: str | None = None
    root: Path | None = None

    @property
    def directory(self) -> Path:
        return Path(self.root) if self.root is not None else Path(self.path).parent


@dataclass
class Result:
    family: str
    label: str
    outcome: str
    exit_code: int | None
    message: str  # the first 300 characters of stderr, or the exception's type and text
    seconds: float


class _Hang(BaseException):
    """Raised by the alarm in the middle of a case that ran past its time limit."""


def _snapshot(root: Path) -> dict:
    """relative path -> sha256 (files) or 'dir' of everything under ``root``."""
    out = {}
    if not root.exists():
        return out
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for f in filenames:
            p = os.path.join(dirpath, f)
            try:
                with open(p, "rb") as fh:
                    out[os.path.relpath(p, root)] = hashlib.sha256(fh.read()).hexdigest()
            except OSError:
                out[os.path.relpath(p, root)] = "unreadable"
    return out


def classify(case: Case, exit_code: int | None, stderr: str, escaped: BaseException | None,
             before: dict, after: dict) -> str:
    """The outcome of one case (see the module docstring); the worst one wins."""
    if isinstance(escaped, _Hang):
        return "hang"
    if escaped is not None:
        return "traceback"
    if exit_code == 0:
        return "silent_accept"
    if any(k not in after or after[k] != v for k, v in before.items()):
        return "lost"
    if set(after) - set(before) or (case.out is not None and Path(case.out).exists()):
        return "leftover"
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    if exit_code != 2 or len(lines) != 1:
        return "unclear"
    line = lines[0]
    if Path(case.path).name not in line or (case.field is not None and case.field not in line):
        return "unclear"
    return "clean"


def run_case(case: Case, family: str = "", time_limit_s: float = TIME_LIMIT_S,
             main: Callable[[list], int] | None = None) -> Result:
    """Run ``main(case.argv)`` (default :func:`tools.cli.main`) with stdout and stderr captured and
    an alarm after ``time_limit_s`` seconds (main thread only), and classify the outcome."""
    if main is None:
        from tools.cli import main
    before = _snapshot(case.directory)
    err, out = io.StringIO(), io.StringIO()
    exit_code, escaped = None, None
    use_alarm = hasattr(signal, "setitimer") and _in_main_thread()

    def on_alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, on_alarm) if use_alarm else None
    t0 = time.perf_counter()
    try:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, time_limit_s)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                exit_code = int(main(list(case.argv)) or 0)
            except SystemExit as e:  # argparse: usage and an error line
                exit_code = e.code if isinstance(e.code, int) else 1
    except BaseException as e:  # noqa: BLE001 - the point is to see every escape
        if isinstance(e, KeyboardInterrupt):
            raise
        escaped = e
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
    seconds = time.perf_counter() - t0
    after = _snapshot(case.directory)
    outcome = classify(case, exit_code, err.getvalue(), escaped, before, after)
    if escaped is not None:
        message = f"{type(escaped).__name__}: {str(escaped)[:250]}"
    else:
        message = err.getvalue().strip()[:300]
    return Result(family, case.label, outcome, exit_code, message, seconds)


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def families() -> dict:
    """name -> module of every family in this package (modules with a ``FAMILY`` attribute)."""
    import tools.fuzz as pkg

    found = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"tools.fuzz.{info.name}")
        if hasattr(module, "FAMILY") and hasattr(module, "cases"):
            found[module.FAMILY] = module
    return found


def run_family(module, n: int, seed: int = 0, workdir: Path | None = None, time_limit_s: float = TIME_LIMIT_S,
               progress: bool = False) -> list[Result]:
    """Make ``n`` cases of one family in ``workdir`` (default: a temporary directory, removed after)
    and run each; every case's directory is removed once it is classified."""
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    owned = workdir is None
    workdir = Path(tempfile.mkdtemp(prefix=f"gidrmbo-fuzz-{module.FAMILY}-")) if owned else Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        with tqdm(total=n, desc=module.FAMILY, unit="case", disable=not progress) as bar:
            for case in module.cases(rng, workdir, n):
                results.append(run_case(case, module.FAMILY, time_limit_s))
                if case.directory.resolve() != workdir.resolve():
                    shutil.rmtree(case.directory, ignore_errors=True)
                bar.update(1)
    finally:
        if owned:
            shutil.rmtree(workdir, ignore_errors=True)
    return results


def tally(results: list[Result]) -> dict:
    """family -> outcome -> count (every outcome listed, zeros included), with the total and the mean
    and longest seconds of one case."""
    table: dict = {}
    secs: dict = {}
    for r in results:
        table.setdefault(r.family, Counter())[r.outcome] += 1
        secs.setdefault(r.family, []).append(r.seconds)
    return {fam: {o: int(c[o]) for o in OUTCOMES} | {"total": int(sum(c.values())),
                                                     "mean_s": round(float(np.mean(secs[fam])), 4),
                                                     "max_s": round(float(np.max(secs[fam])), 3)}
            for fam, c in table.items()}


def as_dict(result: Result) -> dict:
    return asdict(result)


def cases_dir(workdir: Path, i: int) -> Path:
    """A fresh directory for case ``i`` of a family (helper for the families)."""
    d = Path(workdir) / f"case{i:05d}"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    return d


__all__ = ["Case", "Result", "OUTCOMES", "classify", "run_case", "run_family", "families", "tally", "cases_dir"]
