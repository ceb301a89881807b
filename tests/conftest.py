"""Fixtures shared by several test modules."""
import pytest

from tools.cli import main


@pytest.fixture(scope="session")
def real_jog(tmp_path_factory):
    """The real jog-1 (DeepMimic's jogger, 2.8 m/s: 94 mm a frame; 24 frames at 320x240) in ``ds`` and a
    model of CMU subject 2's jog in ``model.npz``: another person's style. Needs the shared takes (the
    caller skips without them)."""
    d = tmp_path_factory.mktemp("real_jog")
    assert main(["generate", "--scene", "jog-1", "--frames", "24", "--fps", "30", "--resolution", "320x240",
                 "--out", str(d / "ds"), "--quiet"]) == 0
    assert main(["train", "--scene", "jog-train-cmu", "--fps", "30", "--out", str(d / "model.npz"), "--quiet"]) == 0
    return d
