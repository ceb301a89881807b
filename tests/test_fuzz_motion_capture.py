"""The BVH and DeepMimic fuzz families: their seeds are valid (the CLI accepts them), every mutation
ends clean (one line naming the file and the field, exit 2, nothing left behind)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tools import fuzz
from tools.cli import main
from tools.fuzz import bvh as fuzz_bvh
from tools.fuzz import deepmimic as fuzz_dm


def test_synthetic_seeds_are_valid(tmp_path, capsys):
    rng = np.random.default_rng(0)
    b = tmp_path / "seed.bvh"
    b.write_text(fuzz_bvh.synthetic_take(rng))
    d = tmp_path / "seed.txt"
    d.write_text(json.dumps(fuzz_dm.synthetic_clip(rng)))
    for p in (b, d):
        assert main(["motion", "info", str(p), "--fps", "30"]) == 0
        assert "frames" in capsys.readouterr().out


@pytest.mark.parametrize("family", ["bvh", "deepmimic"])
def test_family_cases_are_all_clean(tmp_path, family):
    results = fuzz.run_family(fuzz.families()[family], 20, seed=3, workdir=tmp_path)
    bad = [(r.label, r.outcome, r.message) for r in results if r.outcome != "clean"]
    assert not bad, bad[:3]
    assert list(tmp_path.iterdir()) == []  # every case's directory removed
