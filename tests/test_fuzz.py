"""The fuzzer's runner: every outcome is recognised, cases are cleaned up, families are found."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from tools import fuzz
from tools.fuzz import Case, run_case


def _case(tmp_path, field="fps", out=None):
    path = tmp_path / "clip.npz"
    path.write_bytes(b"x")
    return Case("test", ["motion", "info", str(path)], path, out, field, tmp_path)


def _failing(message):
    def main(argv):
        print(message, file=sys.stderr)
        return 2
    return main


def test_outcomes_are_classified(tmp_path):
    c = _case(tmp_path)
    assert run_case(c, main=_failing(f"gidrmbo motion: error: {c.path}: header field 'fps' must be > 0")).outcome == "clean"
    assert run_case(c, main=_failing(f"gidrmbo motion: error: {c.path}: bad")).outcome == "unclear"  # no field
    assert run_case(c, main=_failing("gidrmbo motion: error: field 'fps' must be > 0")).outcome == "unclear"  # no file
    assert run_case(c, main=_failing(f"{c.path}: 'fps'\nsecond line")).outcome == "unclear"
    assert run_case(c, main=lambda argv: 0).outcome == "silent_accept"

    def raises(argv):
        raise EOFError("truncated")
    r = run_case(c, main=raises)
    assert r.outcome == "traceback" and r.message.startswith("EOFError")

    def usage(argv):
        raise SystemExit(2)
    assert run_case(c, main=usage).outcome == "unclear"


def test_hang_is_stopped_at_the_time_limit(tmp_path):
    def spins(argv):
        while True:
            time.sleep(0.01)
    t0 = time.perf_counter()
    assert run_case(_case(tmp_path), time_limit_s=0.2, main=spins).outcome == "hang"
    assert time.perf_counter() - t0 < 5


def test_leftovers_and_lost_files_are_seen(tmp_path):
    c = _case(tmp_path, out=tmp_path / "out")
    msg = f"{c.path}: field 'fps' bad"

    def leaves_partial(argv):
        (tmp_path / "out.partial").mkdir()
        return _failing(msg)(argv)
    assert run_case(c, main=leaves_partial).outcome == "leftover"

    def deletes_input(argv):
        c.path.unlink()
        return _failing(msg)(argv)
    assert run_case(c, main=deletes_input).outcome == "lost"


def test_families_follow_the_interface(tmp_path):
    fams = fuzz.families()
    assert "motion-npz" in fams
    cases = list(fams["motion-npz"].cases(np.random.default_rng(0), tmp_path, 12))
    assert len(cases) == 12
    for c in cases:
        assert isinstance(c, Case) and c.path.exists() and c.argv[0] == "motion"
        assert c.directory.is_dir() and c.directory != tmp_path


def test_run_family_counts_every_case_and_removes_its_files(tmp_path):
    results = fuzz.run_family(fuzz.families()["motion-npz"], 10, seed=1, workdir=tmp_path)
    table = fuzz.tally(results)
    assert table["motion-npz"]["total"] == 10
    assert sum(table["motion-npz"][o] for o in fuzz.OUTCOMES) == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed_motion.npz"]


@pytest.fixture(scope="module")
def fuzz_workdir(tmp_path_factory):
    """One workdir for the families, so the dataset seed is rendered once (the run family reuses it)."""
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("family", ["motion-npz", "model-npz", "camera-json", "dataset", "run"])
def test_every_malformed_input_is_one_clean_line(family, fuzz_workdir):
    """A small sample of each family (the full figure: python -m tools.fuzz --n 1000)."""
    results = fuzz.run_family(fuzz.families()[family], 25, seed=2, workdir=fuzz_workdir)
    bad = [(r.outcome, r.label, r.message) for r in results if r.outcome != "clean"]
    assert bad == []
