"""Starting without the true first pose, and starting again when the track is lost (issue 11).

Pure math over the scorer's objective, no I/O:

- :func:`root_from_silhouettes`: the pelvis place from the silhouettes alone. Each camera's silhouette
  centroid (px) is back-projected to a ray; the point nearest every ray (least squares) is the body's
  centre over the floor (x, y mm); the height is the scorer body's standing pelvis height above the
  floor z = 0.
- :func:`global_search`: every training frame of every model (pose and root sub-vector, i.e. every
  gait phase of every activity) at that place, turned to each of ``headings`` evenly spaced headings,
  is scored; the best few, and their left/right mirrors, are refined by a few rounds of Gaussian
  steps of place, heading and gait phase. Returns the pose, its F, the activity and the cost.
- :class:`LostTrack`: the lost-track test, fed once per frame: F has stayed more than ``f_drop`` below
  its recent median for ``patience`` frames, or the estimate's pelvis is more than ``max_offset_mm``
  (over the floor) from the silhouettes' triangulated centre for ``offset_patience`` frames.
- :class:`SelfStartingTracker`: wraps GIDRMBO (or :class:`estimator.activities.MultiActivityTracker`):
  ``start(observation)`` starts from the silhouettes alone; every ``step`` checks :class:`LostTrack`
  and starts again by itself. The frames and evaluation cost of the start and of each re-start are in
  ``starts_`` (with ``taken``: whether the track went on from it, and ``track_F``: the track's own F in
  that frame) and are counted in ``evaluations`` (so the budget comparison includes them). On the first
  frame seen after a blackout of ``gap_frames`` (5) or more frames it searches at once (reason 'gap') and
  keeps the better of that and the tracker's own step. A re-start is taken only when it scores higher
  than the track; one that the offset test asked for and that scored lower turns the offset test off
  for ``offset_mute`` (30) frames (the silhouettes' centre is then off the body: a long shadow).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenes import layout


def silhouette_centroid(mask, max_side: int = 160) -> np.ndarray | None:
    """Centroid (u, v) px of a binary mask (H, W), pixel centres at integers; None when empty. A mask
    larger than ``max_side`` px on its shorter side is read at every k-th pixel (k chosen so that at
    most ``max_side`` remain; the centroid is then exact to about k px), so that the lost-track test
    costs a fraction of a millisecond per view on every frame."""
    if mask is None:
        return None
    m = np.asarray(mask, dtype=bool)
    k = max(1, min(m.shape) // int(max_side))
    m = m[::k, ::k]
    cols, rows = np.count_nonzero(m, axis=0), np.count_nonzero(m, axis=1)
    n = int(cols.sum())
    if n == 0:
        return None
    return k * np.array([cols @ np.arange(m.shape[1]), rows @ np.arange(m.shape[0])], dtype=np.float64) / n


def triangulate_rays(centres: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The point (3,) nearest (least squares) to rays through ``centres`` (k, 3) along ``directions``
    (k, 3); needs k >= 2 rays that are not parallel."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c, d in zip(centres, directions):
        d = d / np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    return np.linalg.lstsq(A, b, rcond=None)[0]


def silhouette_centre(masks, cameras) -> np.ndarray | None:
    """The body's centre (3,) world mm triangulated from the silhouette centroids of every camera that
    sees it (``cameras`` scaled to each mask's size); None with fewer than two views."""
    C, D = [], []
    for cam, m in zip(cameras, masks):
        uv = silhouette_centroid(m)
        if uv is None:
            continue
        h, w = np.shape(m)
        if (cam.width, cam.height) != (w, h):
            cam = cam.scaled(w, h)
        ray_cam = np.linalg.solve(cam.K, np.array([uv[0], uv[1], 1.0]))
        C.append(cam.center)
        D.append(cam.R.T @ ray_cam)
    if len(C) < 2:
        return None
    return triangulate_rays(np.array(C), np.array(D))


def root_from_silhouettes(masks, cameras, pelvis_height_mm: float) -> np.ndarray | None:
    """Pelvis position (3,) mm from the silhouettes alone: the triangulated centre over the floor, at the
    standing pelvis height ``pelvis_height_mm`` above the floor z = 0. None with fewer than two views."""
    c = silhouette_centre(masks, cameras)
    if c is None:
        return None
    return np.array([c[0], c[1], float(pelvis_height_mm)])


def training_poses(model) -> np.ndarray:
    """Every training frame of a GIDRM as a pose (N, 40) at the origin heading +x: the pose sub-vector's
    joint angles, the root sub-vector's pitch and roll (a relative root keeps them as they are), the
    root height 0 (the caller places it)."""
    pose, root = model.pose_, model.root_
    P = pose.from_features(pose.training_features_)
    R = root.from_features(root.training_features_)
    Y = np.zeros((len(P), layout.STATE_DIM))
    Y[:, layout.POSE] = P
    Y[:, 4:6] = R[:, 4:6]
    return layout.clip_to_limits(Y)


@dataclass(frozen=True)
class StartParams:
    """The global search's settings. Cost: ``headings`` x at most ``phases`` training frames (evenly spaced,
    split evenly over the models) candidates, then the ``keep`` best (at least one per model) and their
    mirrors, then ``rounds`` x ``samples`` steps for each of those starts (one model: 12 x 40 + 6 + 288 =
    774; four: 12 x 40 + 8 + 384 = 872)."""

    headings: int = 12  # evenly spaced headings tried
    phases: int = 40  # at most this many training frames (gait phases) in all, split evenly over the models
    keep: int = 3  # best candidates refined (each also mirrored), split over the models (at least 1 each)
    rounds: int = 4  # refinement rounds
    samples: int = 12  # Gaussian steps per start per round
    sigma_xy_mm: float = 60.0  # refinement step sizes (halved each round)
    sigma_z_mm: float = 20.0
    sigma_yaw: float = 0.2
    sigma_joint: float = 0.03

    def phases_per_model(self, n_models: int) -> int:
        return max(1, self.phases // max(1, n_models))

    def keep_per_model(self, n_models: int) -> int:
        return max(1, self.keep // max(1, n_models))

    def evaluations(self, models, extra: int = 0) -> int:
        """Objective evaluations of one start over ``models`` (GIDRMs), with ``extra`` more starts refined."""
        n = sum(min(len(m.pose_.X_), self.phases_per_model(len(models))) for m in models) * self.headings
        kept = self.keep_per_model(len(models)) * len(models) + int(extra)
        return int(n + 2 * kept * (1 + self.rounds * self.samples))


@dataclass
class StartResult:
    """A start found from the silhouettes: pose (40,), its F, the model (activity) index, the cost."""

    y: np.ndarray
    F: float
    model_index: int
    evaluations: int
    centre: np.ndarray = field(repr=False)


def global_search(score, models, masks, cameras, pelvis_height_mm: float, params: StartParams = StartParams(),
                  rng: np.random.Generator | None = None, offset: np.ndarray | None = None,
                  extra: np.ndarray | None = None, extra_model: int = 0) -> StartResult | None:
    """The best pose for one frame's silhouettes ``masks`` found without any previous estimate.

    ``score(Y) -> F`` (n,) scores poses (n, 40) against the observed masks; ``models``: GIDRMs (one per
    activity). The place comes from :func:`root_from_silhouettes`; every training frame of every model
    (its joint angles, pitch and roll) is tried at every heading; the ``keep`` best (at least each model's
    best) and their left/right mirrors are refined by ``rounds`` rounds of Gaussian steps of place, height, heading and joint angles,
    each round halving the steps (the best of all is returned). None with fewer than two views seen.
    ``offset`` (40,) is added to every training pose: the subject's style, once the tracker has fitted it.
    ``extra`` (k, 40): more starts for the refinement (with their mirrors), moved over the floor to the
    silhouettes' centre, of model ``extra_model``: a re-start passes the track's own estimate, whose heading
    and gait phase the search over training frames may miss (a jog after a blackout).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    root = root_from_silhouettes(masks, cameras, pelvis_height_mm)
    if root is None:
        return None
    yaws = -np.pi + 2 * np.pi * np.arange(params.headings) / params.headings
    cands, owner = [], []
    for k, model in enumerate(models):
        T = training_poses(model) if offset is None else layout.clip_to_limits(training_poses(model) + offset)
        n = min(len(T), params.phases_per_model(len(models)))
        T = T[np.unique(np.linspace(0, len(T) - 1, n).round().astype(int))]
        C = np.repeat(T, len(yaws), axis=0)
        C[:, 0:3] = root
        C[:, layout.YAW] = np.tile(yaws, len(T))
        cands.append(C)
        owner.append(np.full(len(C), k))
    C, owner = np.vstack(cands), np.concatenate(owner)
    F = np.asarray(score(C), dtype=np.float64)
    evals = len(C)
    # the best `keep` candidates, or with several models each model's best: one frame cannot tell a walk's
    # mid-swing from standing, so every activity goes into the refinement and is judged after it
    per_model = params.keep_per_model(len(models))
    best = np.concatenate([np.flatnonzero(owner == k)[np.argsort(-F[owner == k])[:per_model]]
                           for k in range(len(models))])
    starts, start_owner = C[best], owner[best]
    if extra is not None and len(extra):
        E = layout.clip_to_limits(np.atleast_2d(np.asarray(extra, dtype=np.float64)).copy())
        E[:, 0:2] = root[0:2]
        starts, start_owner = np.vstack([starts, E]), np.concatenate([start_owner, np.full(len(E), int(extra_model))])
    starts = np.vstack([starts, layout.mirror(starts)])
    start_owner = np.concatenate([start_owner, start_owner])
    Fs = np.asarray(score(starts), dtype=np.float64)
    evals += len(starts)
    sigma = np.full(layout.STATE_DIM, params.sigma_joint)
    sigma[0:2], sigma[2], sigma[layout.YAW], sigma[4:6] = params.sigma_xy_mm, params.sigma_z_mm, params.sigma_yaw, 0.02
    for r in range(params.rounds):
        s = sigma * 0.5 ** r
        steps = np.repeat(starts, params.samples, axis=0) + rng.normal(size=(len(starts) * params.samples,
                                                                             layout.STATE_DIM)) * s
        steps = layout.clip_to_limits(steps)
        Fn = np.asarray(score(steps), dtype=np.float64).reshape(len(starts), params.samples)
        evals += steps.size // layout.STATE_DIM
        j = np.argmax(Fn, axis=1)
        better = Fn[np.arange(len(starts)), j] > Fs
        starts[better] = steps.reshape(len(starts), params.samples, -1)[np.arange(len(starts)), j][better]
        Fs[better] = Fn[np.arange(len(starts)), j][better]
    i = int(np.argmax(Fs))
    return StartResult(starts[i].copy(), float(Fs[i]), int(start_owner[i]), int(evals), root)


class LostTrack:
    """Decides, frame by frame, that the tracker has lost the body.

    ``update(F, offset_mm)`` with the frame's best F and the distance (mm, over the floor) from the
    estimate's pelvis to the silhouettes' triangulated centre (None: unknown) returns True when F has
    been more than ``f_drop`` below the median of the last ``window`` accepted frames for ``patience``
    frames in a row, or the offset above ``max_offset_mm`` for ``offset_patience`` frames in a row.
    ``reset()`` after a (re-)start.
    """

    def __init__(self, f_drop: float = 8.0, patience: int = 3, max_offset_mm: float = 350.0,
                 offset_patience: int = 2, window: int = 15):
        self.f_drop, self.patience, self.window = float(f_drop), int(patience), int(window)
        self.max_offset_mm, self.offset_patience = float(max_offset_mm), int(offset_patience)
        self.reset()

    def reset(self) -> None:
        self.good_F: list[float] = []
        self.low, self.far = 0, 0

    def update(self, F: float | None, offset_mm: float | None) -> bool:
        if F is not None:
            ref = float(np.median(self.good_F)) if len(self.good_F) >= 3 else None
            if ref is not None and F < ref - self.f_drop:
                self.low += 1
            else:
                self.low = 0
                self.good_F = (self.good_F + [float(F)])[-self.window:]
        if offset_mm is not None and offset_mm > self.max_offset_mm:
            self.far += 1
        elif offset_mm is not None:
            self.far = 0
        return self.low >= self.patience or self.far >= self.offset_patience


class SelfStartingTracker:
    """A tracker that starts from the silhouettes alone and starts again by itself when it loses the body.

    ``inner``: a :class:`estimator.trackers.GIDRMBOTracker` (its ``model``), or a tracker with ``models``
    (one GIDRM per activity) whose ``resume(y, activity=k)`` takes the activity the start found. Same
    interface as every tracker: ``init(y0)`` (a known first pose, no start search), ``start(observation)
    -> y0`` (the first frame's pose from its silhouettes), ``step(observation) -> y``, ``evaluations``
    (the inner tracker's plus every start's), ``history_``; ``starts_``: one dict per (re-)start with its
    frame, evaluations, F and reason ('start', 'F', 'offset', 'gap').

    ``track_start`` (default on): the search at once after a blackout (reason 'gap') also refines the track's
    own estimate of that frame, moved to the silhouettes' centre, beside the best training frames (98
    evaluations more). After a 15-frame blackout the training frames at 12 headings put a jogger (another
    person's jog model) in a worse basin than the coasted track's heading and phase: F -18 against -11 for
    the unoccluded track. A track that is lost (reasons 'F', 'offset') is not a start worth refining.

    Re-starts are paid from the budget: one is made only while the evaluations so far, plus a start's
    cost (:meth:`StartParams.evaluations`), stay within ``budget_factor`` x the default GIDRMBO budget per frame (149) over the
    frames so far plus ``horizon`` frames (a re-start may run ahead of the budget by that many frames).
    """

    def __init__(self, inner, params: StartParams = StartParams(), lost: LostTrack | None = None,
                 restart: bool = True, seed: int = 0, budget_factor: float = 1.5, horizon: int = 10,
                 gap_frames: int = 5, offset_mute: int = 30, track_start: bool = True):
        self.inner, self.params, self.restart, self.seed = inner, params, bool(restart), seed
        self.track_start = bool(track_start)
        self.gap_frames, self.offset_mute = int(gap_frames), int(offset_mute)
        self.budget_factor, self.horizon = float(budget_factor), int(horizon)
        # the default GIDRMBO budget per frame: the (current activity's) full search
        self.base_per_frame_ = getattr(inner, "trackers", [inner])[0].evaluations_per_frame
        self.lost = LostTrack() if lost is None else lost
        self.models = list(getattr(inner, "models", None) or [inner.model])

    @property
    def scorer(self):
        return self.inner.scorer

    @property
    def evaluations(self) -> int:
        return int(self.inner.evaluations) + self.start_evaluations_

    @property
    def evaluations_per_frame(self) -> int:
        return self.inner.evaluations_per_frame

    @property
    def history_(self) -> list[dict]:
        return self.inner.history_

    @property
    def y_(self) -> np.ndarray:
        return self.inner.y_

    @property
    def activities_(self) -> list[str]:
        """The activity believed in per frame, when the inner tracker follows several (AttributeError else)."""
        return self.inner.activities_

    def init(self, y0) -> None:
        """Start from a known pose (no start search); re-starts stay on."""
        self.inner.init(y0)
        self._reset()

    def _reset(self) -> None:
        self.rng_ = np.random.default_rng(self.seed + 7919)
        self.start_evaluations_, self.starts_, self.frame_ = 0, [], 0
        self.unseen_ = 0  # frames in a row without any observation (a blackout)
        self.offset_muted_until_ = 0  # frame until which the offset test is off
        self.lost.reset()

    def _search(self, observation, reason: str, track_y: np.ndarray | None = None) -> StartResult | None:
        scorer = self.inner.scorer
        scorer.observe(observation)
        if not scorer.valid.any():
            return None
        h = float(scorer.body.skeleton.subject.standing_pelvis_height)
        res = global_search(scorer.score, self.models, observation, scorer.cameras, h, self.params, self.rng_,
                            self._style_offset(), extra=None if track_y is None else track_y[None],
                            extra_model=int(getattr(self.inner, "active_", 0)))
        if res is not None:
            self.start_evaluations_ += res.evaluations
            self.starts_.append({"frame": self.frame_, "evaluations": res.evaluations, "F": res.F,
                                 "reason": reason, "activity": res.model_index, "taken": True})
        return res

    def _style_offset(self) -> np.ndarray | None:
        """The inner GIDRMBO tracker's fitted style as a (40,) offset of the training poses (None: none yet)."""
        style = getattr(self.inner, "style_", None)
        if style is None:
            return None
        offset = np.zeros(layout.STATE_DIM)
        offset[self.inner.model.pose_.slice] = style
        return offset

    def _resume(self, res: StartResult) -> None:
        if hasattr(self.inner, "models"):
            self.inner.resume(res.y, activity=res.model_index)
        else:
            self.inner.resume(res.y)
        self.lost.reset()

    def _affordable(self, extra: int = 0) -> bool:
        """Whether a re-start (costing what the last start cost) keeps the run within its budget."""
        cost = self.params.evaluations(self.models, extra=extra)
        allowed = self.budget_factor * self.base_per_frame_ * (self.frame_ + self.horizon)
        return self.evaluations + cost <= allowed

    def start(self, observation) -> np.ndarray:
        """The first frame's pose (40,) from its silhouettes alone (the global search), and start there."""
        self.inner.init(layout.clip_to_limits(np.zeros(layout.STATE_DIM)))
        self._reset()
        res = self._search(observation, "start")
        if res is None:
            raise ValueError("start: fewer than two cameras see the body in the first frame; cannot place it")
        self._resume(res)
        return res.y.copy()

    def step(self, observation) -> np.ndarray:
        self.frame_ += 1
        y = self.inner.step(observation)
        if not self.inner.scorer.valid.any():
            self.unseen_ += 1
            return y
        gap, self.unseen_ = self.unseen_, 0
        if not self.restart:
            return y
        F = self.history_[-1].get("F") if self.history_ else None
        offset = None  # off while the silhouettes' centre is muted (it misled the last re-start)
        if self.frame_ >= self.offset_muted_until_:
            centre = silhouette_centre(observation, self.inner.scorer.cameras)
            offset = None if centre is None else float(np.linalg.norm(y[0:2] - centre[0:2]))
        lost = self.lost.update(F, offset)
        if not (lost or gap >= self.gap_frames > 0):
            return y
        # lost, or after a blackout of gap_frames or more (the body has moved on unseen): search at once
        reason = ("offset" if self.lost.far >= self.lost.offset_patience else "F") if lost else "gap"
        with_track = self.track_start and reason == "gap"
        if not self._affordable(extra=int(with_track)):
            return y
        res = self._search(observation, reason, track_y=y if with_track else None)
        taken = res is not None and (F is None or res.F > F)
        if res is not None:
            self.starts_[-1].update(taken=bool(taken), track_F=None if F is None else float(F))
        if taken:
            self._resume(res)
            y = res.y.copy()
        elif reason == "offset":
            # the silhouettes' centre is off the body (a shadow, a second blob): a search placed there
            # scores worse than the track, so stop trusting the centre for a while
            self.offset_muted_until_ = self.frame_ + self.offset_mute
        self.lost.reset()
        return y
