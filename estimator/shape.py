"""The scorer's body fitted to the person in the images: bone lengths and girth from the first frame.

Trackers score hypotheses with a body model (S1 by default). When the person is built otherwise, the
best silhouette fit is a wrong pose: the arms bend to make up for their length, the legs for theirs,
and the marker error grows (walk-1..3 with the MakeHuman body MH scored with S1: 88 mm; with S1's capsule
body given MH's bone lengths: 54 mm). :func:`fit_shape` scales groups of the base subject's dimensions
(:data:`GROUPS`) so that the body, posed as the first frame's known pose, covers that frame's silhouettes
best (eq. 1's F, higher is better): a cyclic coordinate search with halving steps
(:func:`estimator.local_search.coordinate_ascent`), within
``[1 - bound, 1 + bound]`` per group. The fit depends only on the silhouettes, the pose and the base body
(no random numbers). Its result is a :class:`scenes.skeleton.Subject`; :func:`shaped_body` builds its
coarse scoring body. Every tracker then scores, and its markers are read, with that body.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from estimator.local_search import coordinate_ascent
from scenes import layout
from scenes.skeleton import Subject

# group -> the Subject fields it scales (lengths in mm; "girth": every radius)
GROUPS: dict[str, tuple[str, ...]] = {
    "thigh": ("thigh",),
    "shank": ("shank", "ankle_height"),
    "hips": ("hip_width", "hip_drop"),
    "spine": ("pelvis_to_lumbar", "spine"),
    "neck": ("neck_to_head", "head_top"),
    "shoulders": ("clavicle", "clavicle_drop"),
    "upper_arm": ("upper_arm",),
    "forearm": ("forearm", "hand"),
    "girth": tuple(f.name for f in dataclasses.fields(Subject) if f.name.startswith("r_")),
}


def shaped_subject(base: Subject, scales: dict, name: str | None = None) -> Subject:
    """``base`` with every field of each group in ``scales`` ({group: factor}) multiplied by its factor."""
    changes = {}
    for group, factor in scales.items():
        if group not in GROUPS:
            raise ValueError(f"shape: unknown group {group!r}; expected one of {', '.join(GROUPS)}")
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"shape: group {group!r} needs a positive factor, got {factor}")
        for f in GROUPS[group]:
            v = getattr(base, f)
            changes[f] = tuple(float(x) * factor for x in v) if isinstance(v, tuple) else float(v) * factor
    return dataclasses.replace(base, name=name or f"{base.name}-fitted",
                               description=f"{base.name} fitted to the images", **changes)


def shaped_body(subject: Subject):
    """The coarse scoring body of ``subject`` (not cached: fitted subjects are many)."""
    from scenes.body import build_body

    return build_body(subject, coarse=True)


def fit_shape(base: Subject, cameras, silhouettes, pose, resolution=(320, 240), backend: str = "cpu",
              bound: float = 0.25, step: float = 0.08, min_step: float = 0.01, max_evaluations: int = 400,
              groups=tuple(GROUPS)) -> tuple[Subject, dict]:
    """Scale ``groups`` of ``base`` so that its body posed as ``pose`` (40,) best covers ``silhouettes`` (one
    mask or None per camera): (fitted Subject, {"scales", "F_base", "F", "evaluations"}). ``resolution``
    (width, height) px is the fit's scoring resolution."""
    from render.scorer import Scorer

    pose = layout.validate_poses(pose, where="fit_shape: pose")
    if not 0.0 < bound <= 0.5:
        raise ValueError(f"fit_shape: bound expected in (0, 0.5], got {bound}")
    groups = tuple(groups)
    if not groups or any(g not in GROUPS for g in groups):
        raise ValueError(f"fit_shape: groups expected a non-empty selection of {', '.join(GROUPS)}, got {groups}")
    cache: dict = {}

    def score(scales: dict) -> float:
        key = tuple(round(scales[g], 6) for g in groups)
        if key not in cache:
            body = shaped_body(shaped_subject(base, scales))
            with Scorer(body, cameras, resolution=resolution, backend=backend) as sc:
                sc.observe(silhouettes)
                cache[key] = float(sc.score(pose)[0])
        return cache[key]

    x, best, F0 = coordinate_ascent(lambda v: score(dict(zip(groups, (float(a) for a in v)))), np.ones(len(groups)),
                                    step, min_step, bounds=(1 - bound, 1 + bound),
                                    stop=lambda: len(cache) >= max_evaluations)
    scales = dict(zip(groups, (float(a) for a in x)))
    return shaped_subject(base, scales), {"scales": scales, "F_base": F0, "F": best, "evaluations": len(cache)}


FITTED = "-fitted"  # suffix of a scorer body name fitted to each dataset ("S1-fitted")


def fitted_base(name: str) -> str | None:
    """'S1-fitted' -> 'S1' (a body to fit to each dataset's first frame); any other name -> None."""
    return name[:-len(FITTED)] if name.endswith(FITTED) and len(name) > len(FITTED) else None


def frame_silhouettes(dataset, frame: int) -> list:
    """A dataset frame's masks as trackers see them: None for a view the dataset marks unobserved."""
    sil = [np.asarray(m) for m in np.asarray(dataset.silhouettes[frame])]
    observed = getattr(dataset, "observed", None)
    if observed is not None:
        sil = [m if seen else None for m, seen in zip(sil, np.asarray(observed[frame], bool))]
    return sil


def fittable(base: str) -> None:
    """ValueError unless ``base`` is a parametric subject (S1-S3) whose dimensions the fit can scale."""
    from scenes.skeleton import SUBJECTS

    if base not in SUBJECTS:
        raise ValueError(f"--fit-shape: scales the parametric bodies {', '.join(SUBJECTS)}; {base!r} is a fixed "
                         f"mesh (give --subject S1, say)")


def fit_to_dataset(base: str, dataset, frame: int = 0, **opts) -> tuple[Subject, dict]:
    """:func:`fit_shape` of subject ``base`` to a dataset's frame ``frame`` (its silhouettes and true pose)."""
    from scenes.skeleton import get_subject

    fittable(base)
    return fit_shape(get_subject(base), dataset.cameras, frame_silhouettes(dataset, frame),
                     np.asarray(dataset.poses[frame]), **opts)


def subject_from_fit(base: str, info: dict) -> Subject:
    """The fitted Subject again from a fit's record (``info["scales"]``, e.g. as a run stores it)."""
    from scenes.skeleton import get_subject

    scales = info.get("scales") if isinstance(info, dict) else None
    if not (isinstance(scales, dict) and scales and all(k in GROUPS for k in scales)
            and all(isinstance(v, (int, float)) and np.isfinite(v) and 0.5 <= v <= 2.0 for v in scales.values())):
        raise ValueError(f"shape fit: field 'scales' must map groups of {', '.join(GROUPS)} to factors in [0.5, 2], "
                         f"got {scales!r:.120}")
    try:
        subject = get_subject(str(base))
    except KeyError as e:
        raise ValueError(f"shape fit: field 'base': {e.args[0]}") from None
    return shaped_subject(subject, {str(k): float(v) for k, v in scales.items()})


__all__ = ["GROUPS", "FITTED", "shaped_subject", "shaped_body", "fit_shape", "fitted_base", "fit_to_dataset",
           "subject_from_fit", "frame_silhouettes", "fittable"]
