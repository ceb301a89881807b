"""DeepMimic humanoid3d clips (JSON ``{"Loop": ..., "Frames": [[dt, root pos 3, root quat 4, 12 joints
...], ...]}``, metres, Y up, quaternions w x y z) read into a :class:`scenes.source_take.SourceTake`
and retargeted (:mod:`scenes.retarget`).

Every field is checked before anything is computed: ``Frames`` is 1 to
:data:`scenes.motion.MAX_FRAMES` rows of exactly 44 JSON numbers (no strings, booleans or nulls), all
finite and within :data:`~scenes.source_take.MAX_ABS_VALUE`; each frame's ``dt`` (column 0, the last
frame's excepted) lies in :data:`~scenes.source_take.FRAME_TIME_S`; every quaternion's norm lies in
[0.1, 10] (they are normalised); ``Loop``, when present, is a string. Errors are one line naming the file, the field, the frame and the column.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes.jsonio import parse_json
from scenes.motion import MAX_FRAMES, Motion
from scenes.retarget import Drive, take_to_motion
from scenes.rotations import matrix_to_quat, quat_to_matrix
from scenes.skeleton import axis_angle_matrices
from scenes.source_take import (FRAME_TIME_S, MAX_ABS_VALUE, SourceTake, check_frame_count,
                                read_source_text)

# x_p = x_d (forward), y_p = -z_d (left), z_p = y_d (up)
C_DEEPMIMIC = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
_DM_OFFSETS_M = {  # DeepMimic humanoid3d, metres, Y up, +z = right
    "root": (0, 0, 0), "chest": (0, 0.236151, 0), "neck": (0, 0.223894, 0), "head": (0, 0.175, 0),
    "r_hip": (0, 0, 0.084887), "r_knee": (0, -0.421546, 0), "r_ankle": (0, -0.409870, 0),
    "r_shoulder": (-0.02405, 0.24350, 0.18311), "r_elbow": (0, -0.274788, 0), "r_wrist": (0, -0.258947, 0),
    "l_hip": (0, 0, -0.084887), "l_knee": (0, -0.421546, 0), "l_ankle": (0, -0.409870, 0),
    "l_shoulder": (-0.02405, 0.24350, -0.18311), "l_elbow": (0, -0.274788, 0), "l_wrist": (0, -0.258947, 0),
}
_DM_PARENT = {"root": None, "chest": "root", "neck": "chest", "head": "neck",
              "r_hip": "root", "r_knee": "r_hip", "r_ankle": "r_knee",
              "r_shoulder": "chest", "r_elbow": "r_shoulder", "r_wrist": "r_elbow",
              "l_hip": "root", "l_knee": "l_hip", "l_ankle": "l_knee",
              "l_shoulder": "chest", "l_elbow": "l_shoulder", "l_wrist": "l_elbow"}
# frame columns: name -> (first column, 4 = quaternion w x y z | 1 = revolute angle about local z)
_DM_COLUMNS = {"chest": (8, 4), "neck": (12, 4), "r_hip": (16, 4), "r_knee": (20, 1), "r_ankle": (21, 4),
               "r_shoulder": (25, 4), "r_elbow": (29, 1), "l_hip": (30, 4), "l_knee": (34, 1),
               "l_ankle": (35, 4), "l_shoulder": (39, 4), "l_elbow": (43, 1)}
DM_FRAME_WIDTH = 44

DEEPMIMIC_MAP: dict[str, Drive] = {
    "pelvis": Drive("root"),
    "torso": Drive("chest", ("chest", "neck")),
    "neck": Drive("neck", ("neck", "head")),
}
for _s in "lr":
    DEEPMIMIC_MAP.update({
        f"{_s}_shoulder": Drive(f"{_s}_shoulder", (f"{_s}_shoulder", f"{_s}_elbow")),
        f"{_s}_elbow": Drive(f"{_s}_elbow", (f"{_s}_elbow", f"{_s}_wrist")),
        f"{_s}_hip": Drive(f"{_s}_hip", (f"{_s}_hip", f"{_s}_knee")),
        f"{_s}_knee": Drive(f"{_s}_knee", (f"{_s}_knee", f"{_s}_ankle")),
        f"{_s}_ankle": Drive(f"{_s}_ankle"),
    })


QUAT_NORM = (0.1, 10.0)  # accepted norms of a frame's quaternions (real clips have 0.58..1.06)
_QUAT_COLUMNS = [(4, "root")] + [(c, n) for n, (c, w) in _DM_COLUMNS.items() if w == 4]


def _frames(data, path: Path) -> np.ndarray:
    """The validated ``Frames`` field as a (T, 44) float64 array; ValueError naming the frame/column."""
    if not isinstance(data, dict) or "Frames" not in data:
        raise ValueError(f"{path}: field 'Frames' missing; expected a DeepMimic clip {{\"Loop\", \"Frames\"}}")
    rows = data["Frames"]
    if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_FRAMES:
        got = f"{len(rows)} frames" if isinstance(rows, list) else type(rows).__name__
        raise ValueError(f"{path}: field 'Frames' must be a list of 1 to {MAX_FRAMES} frames, got {got}")
    for r, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != DM_FRAME_WIDTH:
            got = f"{len(row)} values" if isinstance(row, list) else type(row).__name__
            raise ValueError(f"{path}: field 'Frames' must be (T, {DM_FRAME_WIDTH}) numbers (dt, root pos 3, "
                             f"root quat 4, 12 joints); frame {r} has {got}")
        for c, v in enumerate(row):
            if type(v) is not float and (type(v) is not int or abs(v) > MAX_ABS_VALUE):
                what = "a huge integer" if type(v) is int else f"{type(v).__name__} {str(v)[:20]!r}"
                raise ValueError(f"{path}: field 'Frames' frame {r} column {c} must be a number within "
                                 f"+-{MAX_ABS_VALUE:g}, got {what}")
    F = np.array(rows, dtype=np.float64)
    bad = ~(np.abs(F) <= MAX_ABS_VALUE)  # NaN, inf (JSON NaN/Infinity/1e999) and huge values
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{path}: field 'Frames' frame {r} column {c} is {F[r, c]:g}; expected a finite "
                         f"number within +-{MAX_ABS_VALUE:g}")
    lo, hi = FRAME_TIME_S
    dt = F[:-1, 0]
    bad = ~((dt >= lo) & (dt <= hi))
    if bad.any():
        r = int(np.argmax(bad))
        raise ValueError(f"{path}: field 'Frames' frame {r} column 0 (dt) is {dt[r]:g} s; expected "
                         f"{lo:g} to {hi:g} seconds")
    for c, name in _QUAT_COLUMNS:
        n = np.linalg.norm(F[:, c:c + 4], axis=1)
        bad = ~((n >= QUAT_NORM[0]) & (n <= QUAT_NORM[1]))
        if bad.any():
            r = int(np.argmax(bad))
            raise ValueError(f"{path}: field 'Frames' frame {r} columns {c}..{c + 3} ({name} quaternion w x y z) "
                             f"have norm {n[r]:.3g}; expected {QUAT_NORM[0]:g} to {QUAT_NORM[1]:g}")
    return F


def read_deepmimic(path) -> SourceTake:
    """Parse a DeepMimic clip into a :class:`SourceTake` (project axes, mm); ValueError (one line
    naming the file and the field) on anything else, see the module docstring."""
    path = Path(path)
    data = parse_json(read_source_text(path, "DeepMimic JSON clip"), str(path))
    F = _frames(data, path)
    loop = data.get("Loop", "none")
    if not isinstance(loop, str):
        raise ValueError(f"{path}: field 'Loop' must be a string such as \"wrap\" or \"none\", got "
                         f"{type(loop).__name__}")
    names = tuple(_DM_OFFSETS_M)
    check_frame_count(len(F), len(names), str(path), "field 'Frames'")
    parents = tuple(-1 if _DM_PARENT[n] is None else names.index(_DM_PARENT[n]) for n in names)
    C = C_DEEPMIMIC
    offsets = (np.array([_DM_OFFSETS_M[n] for n in names]) * 1000.0) @ C.T
    T = len(F)
    Lm = np.broadcast_to(np.eye(3), (T, len(names), 3, 3)).copy()
    Lm[:, 0] = quat_to_matrix(F[:, 4:8])
    for n, (c, w) in _DM_COLUMNS.items():
        j = names.index(n)
        if w == 4:
            Lm[:, j] = quat_to_matrix(F[:, c:c + 4])
        else:
            Lm[:, j] = axis_angle_matrices(np.array([0, 0, 1.0]), F[:, c])
    Lp = C @ Lm @ C.T  # change of basis of every local rotation
    times = np.concatenate([[0.0], np.cumsum(F[:-1, 0])])
    return SourceTake(path.name, names, parents, offsets, matrix_to_quat(Lp), (F[:, 1:4] * 1000.0) @ C.T,
                      times, {"format": "deepmimic", "loop": loop})


def load_deepmimic(path, fps: float | None = None, subject="S1", floor: str | None = "auto") -> Motion:
    """A DeepMimic clip as a Motion (T x 40) for ``subject``; ``fps=None`` keeps the clip's rate.

    Wrists and clavicles stay zero (the DeepMimic humanoid has no such joints); ankles lose their
    toe-in/out rotation; everything else is exact (see ``meta['dof_sources']``).
    """
    return take_to_motion(read_deepmimic(path), DEEPMIMIC_MAP, fps, subject, floor, attribution(Path(path).name))


def attribution(clip: str) -> str:
    """The credit line of a shared DeepMimic clip (see ``scenes.assets.attributions``)."""
    from scenes.assets import attributions

    return attributions()["deepmimic-shared"]["attribution"] + f" (clip {clip})"
