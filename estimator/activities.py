"""Several activities in one model, and a tracker that follows a motion that changes activity (issue 11).

- :class:`ActivityModel`: one :class:`estimator.gidrm.GIDRM` per activity (e.g. walk, jog, stand, turn)
  and the transitions a person makes between them (each activity's neighbours; default: every other
  activity). Saved as one npz (format ``gidrmbo-activities``): a JSON header with every activity's own
  GIDRM header, and each GIDRM's arrays under ``<activity>/``; no pickle. :func:`load_model` reads either
  kind of model file, so single-GIDRM files keep loading everywhere.
- :class:`MultiActivityTracker`: one GIDRMBO tracker per activity. Each frame the current activity's
  tracker runs its full search; ``probes`` neighbours (in turn) run a small search (``probe_params``), the
  current manifold's own probe from the previous estimate. The frame's estimate is the best-scoring of
  these (a mix by score). The belief switches to a neighbour once the evidence for it, its probes' F
  advantage over the current manifold's probe summed over frames and never below zero (a CUSUM), reaches
  ``evidence``. Every tracker goes on from the frame's estimate. ``activities_``: the activity believed
  in, per frame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator.gidrm import FORMAT as GIDRM_FORMAT
from estimator.gidrm import GIDRM
from estimator.mbo import MBOParams
from estimator.trackers import GIDRMBOTracker
from scenes import atomic, layout

FORMAT = "gidrmbo-activities"
FORMAT_VERSION = 1
# a probe: the linear search's 5 knots only, one round of 4 Boltzmann samples, no eq. 22 (2 x 10), then
# PROBE_ROOT samples of the root's place and heading alone, no fine-tuning: 24 evaluations
PROBE_PARAMS = MBOParams(n_ls=0, n_lns=4, rounds=1)
PROBE_ROOT = 4


class ActivityModel:
    """One GIDRM per activity. ``models``: {name: fitted GIDRM} (one frame rate); ``transitions``: pairs
    (a, b) of activities a person changes between (both ways); None: every pair."""

    def __init__(self, models: dict, transitions=None):
        if not models:
            raise ValueError("activities: expected at least one activity model, got none")
        self.names = [str(n) for n in models]
        self.models = [models[n] for n in models]
        for n in self.names:
            if not n or "/" in n or "=" in n or "," in n:
                raise ValueError(f"activity: expected a name without '/', '=' or ',', got {n!r}")
        rates = {float(m.fps_) for m in self.models}
        if len(rates) != 1:
            raise ValueError(f"activities: the models have different frame rates {sorted(rates)}; train them at one")
        self.fps_ = rates.pop()
        if transitions is None:
            transitions = [(a, b) for i, a in enumerate(self.names) for b in self.names[i + 1:]]
        self.transitions = []
        for a, b in transitions:
            for x in (a, b):
                if x not in self.names:
                    raise ValueError(f"transitions: unknown activity {x!r}; expected one of {', '.join(self.names)}")
            if a != b:
                self.transitions.append((str(a), str(b)))

    def make_tracker(self, scorer, seed: int = 0, fps: float | None = None, **tracker_opts) -> "MultiActivityTracker":
        """The tracker that follows this model's activities (what :func:`estimator.trackers.make_tracker`
        returns for an activity model)."""
        return MultiActivityTracker(self, scorer, seed=seed, fps=fps, **tracker_opts)

    def index(self, name: str) -> int:
        if name not in self.names:
            raise ValueError(f"activity: unknown activity {name!r}; expected one of {', '.join(self.names)}")
        return self.names.index(name)

    def neighbours(self, k: int) -> list[int]:
        """Indices of the activities one transition away from activity ``k``, in model order."""
        a = self.names[k]
        nb = {b for x, b in self.transitions if x == a} | {x for x, b in self.transitions if b == a}
        return [i for i, n in enumerate(self.names) if n in nb]

    def save(self, path) -> None:
        """Write every activity's GIDRM into one .npz (JSON header + arrays, no pickle); atomic replace."""
        path = Path(path)
        header = {"format": FORMAT, "format_version": FORMAT_VERSION, "layout_version": layout.LAYOUT_VERSION,
                  "activities": self.names, "transitions": [list(t) for t in self.transitions], "models": {}}
        arrays = {}
        for name, m in zip(self.names, self.models):
            header["models"][name], sub = m.saved_state()
            arrays.update({f"{name}/{k}": v for k, v in sub.items()})
        atomic.save_npz(path, header, arrays)

    @classmethod
    def load(cls, path) -> "ActivityModel":
        header, arrays = _read(path)
        if header.get("format") != FORMAT:
            raise ValueError(f"{path}: header field 'format' is {header.get('format')!r}, expected {FORMAT!r}")
        if header.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: header field 'format_version' is {header.get('format_version')!r}, "
                             f"expected {FORMAT_VERSION}")
        names, models_meta = header.get("activities"), header.get("models")
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)
                and isinstance(models_meta, dict) and all(isinstance(models_meta.get(n), dict) for n in names)):
            raise ValueError(f"{path}: header fields 'activities' (names) and 'models' (one header each) disagree")
        transitions = header.get("transitions", [])
        if not (isinstance(transitions, list) and all(isinstance(t, list) and len(t) == 2 for t in transitions)):
            raise ValueError(f"{path}: header field 'transitions' must be a list of [from, to] activity names")
        models = {}
        for name in names:
            sub = {k[len(name) + 1:]: v for k, v in arrays.items() if k.startswith(name + "/")}
            models[name] = GIDRM.from_saved_state(models_meta[name], sub, f"{path}: activity {name!r}")
        unused = sorted(k for k in arrays if k.split("/")[0] not in names)
        if unused:
            raise ValueError(f"{path}: array '{unused[0]}' belongs to no activity of header field 'activities'")
        try:
            return cls(models, [tuple(t) for t in transitions])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: header field 'transitions': {str(e).splitlines()[0][:120]}") from None


def _read(path) -> tuple[dict, dict]:
    return atomic.load_npz(path, "model")


def load_model(path):
    """A model file of either kind: a :class:`GIDRM` (``gidrmbo train``) or an :class:`ActivityModel`
    (``gidrmbo train --activity ...``), by its header's 'format'."""
    header, _ = _read(path)
    if header.get("format") == FORMAT:
        return ActivityModel.load(path)
    if header.get("format") == GIDRM_FORMAT:
        return GIDRM.load(path)
    raise ValueError(f"{path}: header field 'format' is {header.get('format')!r}, expected {GIDRM_FORMAT!r} or "
                     f"{FORMAT!r} (train one with `gidrmbo train`)")


class MultiActivityTracker:
    """GIDRMBO over several activity manifolds (see the module docstring).

    ``model``: an :class:`ActivityModel`; ``probes``: neighbours probed per frame (taken in turn);
    ``probe_params`` and ``probe_root``: their search (:data:`PROBE_PARAMS` and :data:`PROBE_ROOT` root-only
    samples, 24 evaluations each). Switching:

    - ``evidence`` (F units): a neighbour b is switched to once S_b >= ``evidence``, where after each of
      its probes S_b = max(0, S_b + F_b - F_current) (F_current: the current manifold's probe that frame).
      Two probes that win by 0.5 switch, as one that wins by 1.0 does; S_b is never below zero, so a
      manifold that lost for a while is not held back.
    - warm probes: a neighbour's probe goes on from its own last probe (made within ``warm_frames``
      frames), unless that scored more than ``warm_gap`` below the current manifold's probe; otherwise it
      starts from the frame's previous estimate. A manifold then gets a few frames to fit a body that
      another manifold is tracking, instead of one small search from the other's pose.
    - for ``settle`` frames after a (re-)start, whose activity comes from one frame's silhouettes, every
      other activity is probed each frame and one win by ``margin`` switches.

    Measured on the `mixed` scene (30 fps, ``--init auto``, tracker seeds 0-11), against the rule before
    (two probe wins by 0.5 in a row, probes from the previous estimate without root samples): the right
    activity in 92.8 % of the frames (worst run 89.8 %) against 87.0 % (70.6 %), the longest switch 7
    frames against 34 (and one run that never switched), 14.5 mm against 26.2 (worst run 17.7 against 68.6).
    Without the probes' root samples: 89.0 % and 32 frames (a standing manifold's probe could not turn
    to the heading a turning track had left the body at); without the warm probes: 90.6 %, 27.4 mm.
    (These before the turn-around sample, ``turn_check``, which the full searches here use instead of the
    left/right swap: over 36 runs on three draws of the scene it took the mean from 19.6 to 17.6 mm and
    the worst run from 133.9 to 59.1 mm, a standing body a re-start had put facing backwards.)

    ``tracker_opts`` go to every activity's full :class:`GIDRMBOTracker`. Interface of every tracker
    (``init``, ``step``, ``evaluations``, ``history_``) plus ``resume(y, y_before=None, activity=None)``,
    ``models`` and ``activities_``.
    """

    def __init__(self, model: ActivityModel, scorer, seed: int = 0, fps: float | None = None, probes: int = 1,
                 probe_params: MBOParams = PROBE_PARAMS, probe_root: int = PROBE_ROOT, evidence: float = 1.0,
                 warm_gap: float = 3.0, warm_frames: int = 2,
                 margin: float = 0.5, settle: int = 5, **tracker_opts):
        self.model, self.scorer, self.seed = model, scorer, seed
        self.models = model.models
        self.n_probes, self.evidence, self.margin, self.settle = int(probes), float(evidence), float(margin), int(settle)
        self.warm_gap, self.warm_frames = float(warm_gap), int(warm_frames)
        if self.n_probes < 0 or not self.evidence > 0 or int(probe_root) < 0:
            raise ValueError(f"probes >= 0, evidence > 0 and probe_root >= 0 expected, got {probes}, {evidence}, "
                             f"{probe_root}")
        # no left/right swap sample here: measured on the 15 fps mixed scene, activity right in 78 % of the
        # frames with it against 89 % without (a standing body believed turning); equal at 30 fps (87 %)
        # a turn-around sample instead: a re-start can put a standing body facing backwards (see
        # GIDRMBOTracker's turn_check)
        tracker_opts = {"swap_check": False, "turn_check": True, **tracker_opts}
        # the probes start from the pose the full searches start from (predict_pose): with it on for one
        # and off for the other, single seeds of the mixed scene lost the body for 30-61 frames
        self.trackers = [GIDRMBOTracker(m, scorer, seed=seed + 101 * k, fps=fps, **tracker_opts)
                         for k, m in enumerate(self.models)]
        self.probe_trackers = [GIDRMBOTracker(m, scorer, params=probe_params, h_bar=0, h_root=int(probe_root),
                                              keep_previous=False, seed=seed + 101 * k + 53, fps=fps,
                                              predict_pose=tracker_opts.get("predict_pose", True))
                               for k, m in enumerate(self.models)]

    @property
    def evaluations(self) -> int:
        return int(sum(t.evaluations for t in self.trackers + self.probe_trackers))

    @property
    def evaluations_per_frame(self) -> int:
        """The current activity's full search plus the probes of one frame (its own and its neighbours')."""
        nb = len(self.model.neighbours(self.active_)) if hasattr(self, "active_") else len(self.models) - 1
        n = min(self.n_probes, nb)
        return self.trackers[0].evaluations_per_frame + (n + (n > 0)) * self.probe_trackers[0].evaluations_per_frame

    @property
    def activity_(self) -> str:
        return self.model.names[self.active_]

    def nearest_activity(self, y) -> int:
        """The activity whose training poses come nearest the pose of ``y`` (40,) (scaled joint angles)."""
        d = []
        for m in self.models:
            F = m.pose_.features(np.asarray(y)[layout.POSE])[0] - m.pose_.training_features_
            d.append(float(np.min(np.einsum("nd,nd->n", F, F))) * m.pose_.scale_ ** 2)
        return int(np.argmin(d))

    def init(self, y0) -> None:
        """Start from a known pose, in the activity whose training poses come nearest it."""
        for t in self.trackers + self.probe_trackers:
            t.init(y0)
        self.y_ = self.trackers[0].y_.copy()
        self.y_before_ = None
        self.history_ = []
        self.active_ = self.nearest_activity(self.y_)
        self.activities_ = [self.activity_]  # frame 0's
        self.turn_, self.frame_ = 0, 0
        self._forget(settle=0)

    def _forget(self, settle: int) -> None:
        """A (re-)start: no evidence for any neighbour, no warm probes."""
        self.evidence_ = np.zeros(len(self.models))
        self.warm_: dict = {}  # activity -> (frame, its probe's pose, the pose that probe started from)
        self.settling_ = int(settle)

    def resume(self, y, y_before=None, activity: int | None = None) -> None:
        """Go on from ``y`` (a re-start) in ``activity`` (index; default the nearest by pose)."""
        self.active_ = self.nearest_activity(y) if activity is None else int(activity)
        self.trackers[self.active_].resume(y, y_before)
        self.y_, self.y_before_ = np.asarray(y, dtype=np.float64).copy(), y_before
        self._forget(settle=self.settle)
        self.activities_[-1] = self.activity_  # the belief of the frame it re-started at

    def _probe(self, k: int, observation, y_prev, y_before) -> tuple[float, np.ndarray, np.ndarray]:
        """Activity k's own best fit of this frame, from its own recent probe (warm) or from the last
        estimate: (F, pose, the pose it started from)."""
        probe = self.probe_trackers[k]
        warm = self.warm_.get(k) if k != self.active_ else None
        if warm is not None and self.frame_ - warm[0] <= self.warm_frames:
            probe.resume(warm[1], warm[2])
        else:
            probe.resume(y_prev, y_before)
        start = probe.y_.copy()
        y = probe.step(observation)
        return float(probe.history_[-1]["F"]), y, start

    def step(self, observation) -> np.ndarray:
        self.frame_ += 1
        a = self.active_
        full = self.trackers[a]
        y_prev, y_before = self.y_, self.y_before_
        y = full.step(observation)
        F = full.history_[-1].get("F")
        best, probed = (F, y, a), {}
        settling = self.settling_ > 0
        self.settling_ = max(0, self.settling_ - 1)
        nb = [k for k in range(len(self.models)) if k != a] if settling else self.model.neighbours(a)
        if F is not None and nb and self.n_probes:  # observed: the current manifold's probe against its neighbours'
            n_probes = len(nb) if settling else min(self.n_probes, len(nb))
            Fa, ya, _ = self._probe(a, observation, y_prev, y_before)
            probed[self.model.names[a]] = Fa
            if Fa > best[0]:
                best = (Fa, ya, a)
            switch = None
            for j in range(n_probes):
                b = nb[(self.turn_ + j) % len(nb)]
                Fb, yb, start = self._probe(b, observation, y_prev, y_before)
                if Fb >= Fa - self.warm_gap:  # close enough to the current manifold to go on from
                    self.warm_[b] = (self.frame_, yb.copy(), start)
                else:
                    self.warm_.pop(b, None)
                probed[self.model.names[b]] = Fb
                if not settling:
                    self.evidence_[b] = max(0.0, self.evidence_[b] + Fb - Fa)
                won = Fb > Fa + self.margin if settling else self.evidence_[b] >= self.evidence
                if won and (switch is None or self.evidence_[b] > self.evidence_[switch]):
                    switch = b
                if Fb > best[0]:
                    best = (Fb, yb, b)
            self.turn_ += 1
            y = best[1]
            if best[1] is not full.y_:
                full.resume(y, y_prev)
            if switch is not None:
                self.trackers[switch].resume(y, y_prev)
                self.active_ = switch
                self.evidence_[:] = 0.0  # the other manifolds' warm probes stay
        self.y_before_, self.y_ = y_prev, y.copy()
        self.history_.append({"F": None if best[0] is None else float(best[0]), "evaluations": self.evaluations,
                              "activity": self.activity_, "observed": F is not None, "F_current": F,
                              "probes": probed})
        self.activities_.append(self.activity_)
        return y.copy()
