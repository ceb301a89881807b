"""GIDRM (spec 2, paper 3.2): one GPDM + OLS back-mapping per sub-vector, root 0:6 and pose 6:40.

``GIDRM().fit(motions)`` -> ``transform(Y)`` (g: data -> latent) returns ``(X_root, X_pose)``;
``inverse_transform(X_root, X_pose)`` (f: latent -> data) returns Y (n, 40). Each sub-vector model is
also reachable on its own (``model.root_``, ``model.pose_``; :class:`SubVectorModel`) because the
manifold search works on one sub-vector at a time.

Features fed to the GPDM and to the back-mapping (all in one unit per sub-vector, then divided by one
common scale so the GPDM sees O(1) numbers; per-dimension scales are still learned by W):

- root: ``[x, y, z, L cos(yaw), L sin(yaw), L pitch, L roll]`` in mm, ``L = lever_mm`` (1000 mm,
  about the pelvis-to-extremity distance, so one radian of heading moves a body point about as far
  as one metre of travel). The heading enters as (cos, sin): yaw passing +-pi is a smooth step in
  feature space, so the latent ring cannot tear there; f maps back with ``atan2``. Root position is
  absolute, as in the paper.
- pose: the 34 joint angles in radians, unscaled per DOF (a common unit; standardising each DOF would
  blow small, noisy DOFs up to the weight of the hips and knees).

Training window: whole gait cycles (:func:`cycle_window` finds the window whose pose comes back
closest to where it began). A sub-vector whose window comes back to its start is trained as one
closed cycle (``cyclic="auto"``: the dynamics also step from the last frame to the first) because a
real take never repeats exactly and a plain GPDM leaves the ring open by that cycle-to-cycle
difference; the manifold search wraps ring indices anyway. Measured on 10 one-cycle windows of
DeepMimic long_walk1 at 30 Hz: ring closed (start-end gap < 2 median steps) in 9/10 with the cyclic
pose GPDM, 0/10 without; one cycle at 30 Hz closes better than two cycles (4/10) or one cycle at
60 Hz (6/10). Raw yaw instead of
(cos, sin) tears the root ring (largest step 53x the median on the walk-loop scene, yaw error up to
3 rad) where (cos, sin) gives 1.3x and 0.03 rad.

Saved as one npz (``save``/``load``): a JSON header (format, layout version, settings) plus arrays,
no pickle.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scenes import rootmotion
from estimator.backmap import OLSBackMap
from estimator.gpdm import GPDM
from estimator.sparse_gpdm import gpdm_from_state, make_gpdm
from scenes import atomic, layout

FORMAT = "gidrmbo-gidrm"
FORMAT_VERSION = 1
SUBVECTORS = ("root", "pose")
CYCLIC = ("auto", "none", "pose", "root", "both")


def closure_gap(F: np.ndarray) -> float:
    """Gap from the last frame of a sequence (n, d) back to its first, in median frame steps. A window
    of whole cycles ``[start, stop)`` (frame ``stop`` repeats ``start``) has a gap of about 1."""
    F = np.asarray(F, dtype=np.float64)
    steps = np.linalg.norm(np.diff(F, axis=0), axis=1)
    med = float(np.median(steps)) if len(steps) else 0.0
    gap = float(np.linalg.norm(F[-1] - F[0]))
    return gap / med if med > 0 else (0.0 if gap == 0 else np.inf)


def root_features(Yr: np.ndarray, lever_mm: float) -> np.ndarray:
    """Root sub-vectors (n, 6) -> features (n, 7) in mm: position, L cos/sin yaw, L pitch, L roll."""
    yaw, pitch, roll = Yr[:, 3], Yr[:, 4], Yr[:, 5]
    return np.column_stack([Yr[:, 0:3], lever_mm * np.cos(yaw), lever_mm * np.sin(yaw),
                            lever_mm * pitch, lever_mm * roll])


def root_from_features(F: np.ndarray, lever_mm: float) -> np.ndarray:
    """Inverse of :func:`root_features` (yaw by atan2, so the (cos, sin) pair need not be unit)."""
    return np.column_stack([F[:, 0:3], np.arctan2(F[:, 4], F[:, 3]), F[:, 5] / lever_mm, F[:, 6] / lever_mm])


# relative root: root-motion vectors (scenes.rootmotion) weighted so that each feature is a length in
# pelvis heights moved in REL_TAU_S: velocities x tau, angles x REL_LEVER (one radian of yaw rate, pitch or
# roll moves a body point about one pelvis height per radian)
REL_TAU_S = 1.0 / 30.0
REL_LEVER = 1.0
_REL_WEIGHTS = np.array([REL_TAU_S, REL_TAU_S, REL_TAU_S, REL_LEVER * REL_TAU_S, REL_LEVER, REL_LEVER])
ROOT_MODES = ("relative", "absolute")


class SubVectorModel:
    """GPDM + back-mapping for one sub-vector. ``transform`` takes the sub-vector's raw values
    (root: 6 values mm/rad; pose: 34 radians), ``inverse_transform`` returns them.

    Attributes: ``name``, ``slice``, ``gpdm_``, ``backmap_``, ``X_`` (training latents, (N, q), the ring),
    ``lengths_`` (frames per training sequence), ``offset_`` / ``scale_`` of the features.
    """

    def __init__(self, name: str, lever_mm: float = 1000.0, mode: str = "absolute"):
        if name not in SUBVECTORS:
            raise ValueError(f"sub-vector: expected one of {SUBVECTORS}, got {name!r}")
        if mode not in ROOT_MODES:
            raise ValueError(f"root: expected one of {', '.join(ROOT_MODES)}, got {mode!r}")
        self.name, self.lever_mm = name, float(lever_mm)
        self.mode = mode if name == "root" else "absolute"
        self.slice = layout.ROOT if name == "root" else layout.POSE

    @property
    def relative(self) -> bool:
        """True for a relative root: its values are root-motion vectors (scenes.rootmotion), not places."""
        return self.mode == "relative"

    @property
    def dim(self) -> int:
        return self.slice.stop - self.slice.start

    def _check_raw(self, Ys) -> tuple[np.ndarray, bool]:
        Ys = np.asarray(Ys, dtype=np.float64)
        single = Ys.ndim == 1
        Ys = np.atleast_2d(Ys)
        if Ys.shape[1] != self.dim:
            raise ValueError(f"GIDRM {self.name}: expected ({self.dim},) or (n, {self.dim}) values, got {np.shape(Ys)}")
        return Ys, single

    def raw_features(self, Ys: np.ndarray) -> np.ndarray:
        """Unscaled features (absolute root: mm; relative root: pelvis heights; pose: radians)."""
        if self.name == "pose":
            return Ys
        return Ys * _REL_WEIGHTS if self.relative else root_features(Ys, self.lever_mm)

    def features(self, Ys) -> np.ndarray:
        """Scaled features fed to the GPDM and the back-mapping."""
        Ys, _ = self._check_raw(Ys)
        return (self.raw_features(Ys) - self.offset_) / self.scale_

    def from_features(self, F: np.ndarray) -> np.ndarray:
        R = F * self.scale_ + self.offset_
        if self.name == "pose":
            return R
        return R / _REL_WEIGHTS if self.relative else root_from_features(R, self.lever_mm)

    def fit(self, seqs: list[np.ndarray], gpdm: GPDM, backmap: OLSBackMap) -> "SubVectorModel":
        raw = [self.raw_features(s) for s in seqs]
        allf = np.vstack(raw)
        self.offset_ = allf.mean(axis=0)
        rms = float(np.sqrt(np.mean((allf - self.offset_) ** 2)))
        self.scale_ = rms if rms > 0 else 1.0
        F = [(r - self.offset_) / self.scale_ for r in raw]
        self.gpdm_ = gpdm.fit(F)
        self.backmap_ = backmap.fit(np.vstack(F), self.gpdm_.X_)
        return self

    @property
    def X_(self) -> np.ndarray:
        return self.gpdm_.X_

    @property
    def lengths_(self) -> np.ndarray:
        return self.gpdm_.lengths_

    def transform(self, Ys) -> np.ndarray:
        """g: raw sub-vector values (n, dim) or (dim,) -> latent (n, q) or (q,)."""
        Ys, single = self._check_raw(Ys)
        x = self.backmap_.transform(self.features(Ys))
        return x[0] if single else x

    def inverse_transform(self, X, return_var: bool = False):
        """f (eq. 6): latent (n, q) or (q,) -> raw sub-vector values (n, dim) or (dim,).
        With ``return_var`` also the GP predictive variance of the scaled features, (n, n_features)."""
        X = np.asarray(X, dtype=np.float64)
        single = X.ndim == 1
        if not return_var:  # the hot path of the manifold search: no variance solve
            out = self.from_features(self.gpdm_.predict(np.atleast_2d(X), return_var=False))
            return out[0] if single else out
        mean, var = self.gpdm_.predict(np.atleast_2d(X))
        out = self.from_features(mean)
        if single:
            out, var = out[0], var[0]
        return out, var

    @property
    def training_features_(self) -> np.ndarray:
        """The scaled features of the training frames (N, n_features), in time order."""
        if getattr(self, "_train_F", None) is None or self._train_F[0] is not self.gpdm_:
            self._train_F = (self.gpdm_, self.gpdm_.Y_ + self.gpdm_.mean_)
        return self._train_F[1]

    def nearest_frame(self, ys) -> int:
        """Index of the training frame whose (scaled) features are nearest those of ``ys`` (dim,)."""
        d = self.features(ys)[0] - self.training_features_
        return int(np.argmin(np.einsum("nd,nd->n", d, d)))

    def next_latent(self, X) -> np.ndarray:
        """Mean latent dynamics step x_t -> x_t+1 (for trackers)."""
        return self.gpdm_.predict_dynamics(X)

    def get_state(self, prefix: str) -> tuple[dict, dict]:
        gm, ga = self.gpdm_.get_state()
        bm, ba = self.backmap_.get_state()
        meta = {"lever_mm": self.lever_mm, "mode": self.mode, "scale": self.scale_, "gpdm": gm, "backmap": bm}
        arrays = {f"{prefix}.offset": self.offset_}
        arrays.update({f"{prefix}.gpdm.{k}": v for k, v in ga.items()})
        arrays.update({f"{prefix}.backmap.{k}": v for k, v in ba.items()})
        return meta, arrays

    @classmethod
    def from_state(cls, name: str, meta: dict, arrays: dict) -> "SubVectorModel":
        m = cls(name, meta["lever_mm"], meta.get("mode", "absolute"))
        m.scale_ = float(meta["scale"])
        m.offset_ = np.asarray(arrays[f"{name}.offset"], np.float64)
        pick = lambda p: {k[len(p):]: v for k, v in arrays.items() if k.startswith(p)}  # noqa: E731
        m.gpdm_ = gpdm_from_state(meta["gpdm"], pick(f"{name}.gpdm."))
        m.backmap_ = OLSBackMap.from_state(meta["backmap"], pick(f"{name}.backmap."))
        return m


def subject_height(subject: str | None) -> float:
    """Standing pelvis height (mm) of a subject by name (None: S1), the relative root's unit of length."""
    from scenes.skeleton import get_subject

    return float(get_subject(subject or "S1").standing_pelvis_height)


def _as_pose_sequences(motions) -> tuple[list[np.ndarray], list[dict]]:
    """Motions (a Motion, an (n, 40) array, or a list of them) -> list of (n_i, 40) arrays + info."""
    from scenes.motion import Motion

    if isinstance(motions, (Motion, np.ndarray)):
        motions = [motions]
    seqs, info = [], []
    for i, m in enumerate(motions):
        if isinstance(m, Motion):
            seqs.append(m.poses)
            info.append({"source": m.source, "fps": m.fps, "subject": m.subject, "frames": len(m)})
        else:
            P = layout.validate_poses(m, where=f"GIDRM.fit: motion {i}")
            seqs.append(P)
            info.append({"source": f"array {i}", "fps": None, "subject": None, "frames": len(P)})
    if not seqs:
        raise ValueError("GIDRM.fit: expected at least one motion, got none")
    return seqs, info


class GIDRM:
    """Gaussian incremental dimension reduction model, scikit-learn style.

    Parameters: ``q`` latent dimension (3, paper); ``balanced`` GPDM; ``kappa``; ``max_iter`` of each
    GPDM fit; ``epsilon`` / ``rel_epsilon`` / ``width`` / ``width_scale`` of the back-mappings (see
    :class:`OLSBackMap`; the same relative settings for both sub-vectors); ``lever_mm`` weight of the
    root angles; ``cyclic`` which sub-vectors' training sequences are closed cycles: "auto" (default)
    closes a sub-vector's GPDM when every training sequence comes back to its first frame within
    ``closure_steps`` median frame steps (:func:`closure_gap`; a whole-cycle window of a real walk at
    30 Hz measures 1.0-2.7 for the pose, its absolute root position 20-90; one lap of the walk-loop scene
    about 1 for both), or "none" / "pose" / "root" / "both" to force it. Closing a window that is not whole
    cycles ties different poses together and breaks the back-mapping, hence the check.
    ``noise_floor`` see :class:`GPDM`; ``seed``; ``verbose`` shows tqdm bars.
    ``root``: "relative" (default) models the root as motion (:mod:`scenes.rootmotion`: velocity in
    the heading frame, vertical velocity, yaw rate, pitch, roll, lengths in pelvis heights), so the model does not
    depend on where the person walks or which way they head; "absolute" is the paper's root (position and
    heading in the world), which only tracks a test motion that retraces the training path.
    ``fps``: the frame rate of training arrays that are not :class:`Motion` objects (Motions carry theirs).

    Learned: ``root_`` and ``pose_`` (:class:`SubVectorModel`), ``training_`` (one dict per training
    motion: source, fps, subject, frames), ``fps_`` (the training frame rate), ``height_mm_`` (standing
    pelvis height of the first training subject).
    """

    def __init__(self, q: int = 3, balanced: bool = True, kappa: float = 1e3, max_iter: int = 300,
                 epsilon: float | None = None, rel_epsilon: float = 1e-3, width: float | None = None,
                 width_scale: float = 1.0, lever_mm: float = 1000.0, cyclic: str = "auto", closure_steps: float = 3.0,
                 noise_floor: float = 1e-8, seed: int = 0, verbose: bool = False, root: str = "relative",
                 fps: float = 30.0):
        if root not in ROOT_MODES:
            raise ValueError(f"GIDRM: root must be one of {', '.join(ROOT_MODES)}, got {root!r}")
        self.root, self.fps = root, fps
        if cyclic not in CYCLIC:
            raise ValueError(f"GIDRM: cyclic must be one of {', '.join(CYCLIC)}, got {cyclic!r}")
        self.cyclic, self.closure_steps, self.noise_floor = cyclic, closure_steps, noise_floor
        self.q, self.balanced, self.kappa, self.max_iter = q, balanced, kappa, max_iter
        self.epsilon, self.rel_epsilon, self.width, self.width_scale = epsilon, rel_epsilon, width, width_scale
        self.lever_mm, self.seed, self.verbose = lever_mm, seed, verbose

    def get_params(self) -> dict:
        return {k: getattr(self, k) for k in ("q", "balanced", "kappa", "max_iter", "epsilon", "rel_epsilon",
                                                "width", "width_scale", "lever_mm", "cyclic", "closure_steps",
                                                "noise_floor", "seed", "verbose", "root", "fps")}

    def fit(self, motions) -> "GIDRM":
        """Fit both sub-vector models to one or more motions (Motion or (n, 40) arrays, time order)."""
        seqs, self.training_ = _as_pose_sequences(motions)
        rates = {float(i["fps"] or self.fps) for i in self.training_}
        if len(rates) != 1:
            raise ValueError(f"GIDRM.fit: training motions have different frame rates {sorted(rates)}; "
                             f"resample them to one rate first")
        self.fps_ = rates.pop()
        heights = [subject_height(i["subject"]) for i in self.training_]
        self.height_mm_ = heights[0]
        for name in SUBVECTORS:
            sub = SubVectorModel(name, self.lever_mm, self.root)
            if sub.relative:
                # rounded to 1e-10 (pelvis heights, rad): a rigidly moved or turned take differs from the
                # original by 1e-14 of rounding, which the fit would otherwise amplify into another optimum
                parts = [np.round(rootmotion.root_motion(s[:, sub.slice], self.fps_, h), 10)
                         for s, h in zip(seqs, heights)]
            else:
                parts = [s[:, sub.slice] for s in seqs]
            if self.cyclic == "auto":
                cyclic = all(len(p) >= 3 and closure_gap(sub.raw_features(p)) < self.closure_steps for p in parts)
            else:
                cyclic = self.cyclic in (name, "both")
            gp = make_gpdm(sum(len(p) for p in parts), q=self.q, balanced=self.balanced, kappa=self.kappa,
                           max_iter=self.max_iter, seed=self.seed, verbose=self.verbose, cyclic=cyclic,
                           noise_floor=self.noise_floor)  # exact for small N, inducing-point above
            bm = OLSBackMap(epsilon=self.epsilon, width=self.width, rel_epsilon=self.rel_epsilon,
                            width_scale=self.width_scale)
            sub.fit(parts, gp, bm)
            setattr(self, f"{name}_", sub)
        return self

    def _check(self):
        if not hasattr(self, "pose_"):
            raise RuntimeError("GIDRM: call fit() (or GIDRM.load) first")

    def transform(self, Y, height_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """g: poses (n, 40) or (40,) -> (X_root, X_pose), each (n, q) (or (q,) for one pose).

        With a relative root, Y is a sequence at the training rate ``fps_`` (its root motion is taken
        frame to frame) of a body of standing pelvis height ``height_mm`` (default: the training subject's).
        """
        self._check()
        single = np.ndim(Y) == 1
        Y = layout.validate_poses(Y, where="GIDRM.transform")
        R = Y[:, layout.ROOT]
        if self.root_.relative:
            R = rootmotion.root_motion(R, self.fps_, height_mm or self.height_mm_)
        xr, xp = self.root_.transform(R), self.pose_.transform(Y[:, layout.POSE])
        return (xr[0], xp[0]) if single else (xr, xp)

    def inverse_transform(self, X_root, X_pose, start=None, height_mm: float | None = None) -> np.ndarray:
        """f: latents (n, q) each (or (q,)) -> poses (n, 40) (or (40,)).

        With a relative root the latents are a sequence at ``fps_``: its root path is integrated from
        ``start`` (a root (6,) or pose (40,); default the origin, heading +x) for a body of standing pelvis
        height ``height_mm`` (default: the training subject's).
        """
        self._check()
        single = np.ndim(X_root) == 1 and np.ndim(X_pose) == 1
        yr = np.atleast_2d(self.root_.inverse_transform(np.atleast_2d(X_root)))
        yp = np.atleast_2d(self.pose_.inverse_transform(np.atleast_2d(X_pose)))
        if len(yr) != len(yp):
            raise ValueError(f"GIDRM.inverse_transform: {len(yr)} root latents but {len(yp)} pose latents")
        if self.root_.relative:
            r0 = np.zeros(6) if start is None else np.asarray(start, dtype=np.float64).reshape(-1)[:6]
            yr = rootmotion.integrate_sequence(r0, yr, 1.0 / self.fps_, height_mm or self.height_mm_)
        Y = np.hstack([yr, yp])
        return Y[0] if single else Y

    def reconstruct(self, Y) -> np.ndarray:
        """f(g(y)) for poses (n, 40) (a relative root is integrated from Y[0]'s root)."""
        Y = layout.validate_poses(Y, where="GIDRM.reconstruct")
        return self.inverse_transform(*self.transform(Y), start=Y[0])

    # --- one-file save / load -------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the fitted model to one .npz (JSON header + arrays, no pickle); atomic replace."""
        atomic.save_npz(path, *self.saved_state())

    def saved_state(self) -> tuple[dict, dict]:
        """(JSON header, arrays) of the fitted model, as :meth:`save` writes them."""
        self._check()
        header = {"format": FORMAT, "format_version": FORMAT_VERSION, "layout_version": layout.LAYOUT_VERSION,
                  "params": self.get_params(), "training": self.training_, "fps": self.fps_,
                  "height_mm": self.height_mm_, "sub": {}}
        arrays = {}
        for name in SUBVECTORS:
            meta, arr = getattr(self, f"{name}_").get_state(name)
            header["sub"][name] = meta
            arrays.update(arr)
        return header, arrays

    @classmethod
    def load(cls, path) -> "GIDRM":
        """Read a model written by :meth:`save`; the header's fields and every array's dtype, shape
        (consistent across arrays), finiteness and range are checked first (:func:`check_state`)."""
        path = Path(path)
        header, arrays = atomic.load_npz(path, "GIDRM model", max_bytes=MAX_MODEL_ARRAY_BYTES)
        return cls.from_saved_state(header, arrays, str(path))

    @classmethod
    def from_saved_state(cls, header: dict, arrays: dict, where: str) -> "GIDRM":
        """The model of a (header, arrays) pair of :meth:`saved_state`, checked first; errors name ``where``."""
        path = where
        fmt = header.get("format")
        if fmt != FORMAT:
            raise ValueError(f"{path}: header field 'format' is {fmt!r}, expected {FORMAT!r} "
                             f"(train one with `gidrmbo train`)"[:300])
        if header.get("layout_version") != layout.LAYOUT_VERSION:
            raise ValueError(f"{path}: header field 'layout_version' is {header.get('layout_version')!r}, this code "
                             f"uses layout {layout.LAYOUT_VERSION!r}; retrain the model"[:300])
        if header.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: header field 'format_version' is {header.get('format_version')!r}, expected "
                             f"{FORMAT_VERSION}"[:300])
        check_state(header, arrays, where)
        try:
            m = cls(**{"root": "absolute", **header["params"]})  # models from before the relative root
            m.training_ = header["training"]
            m.fps_ = float(header.get("fps", m.fps))
            m.height_mm_ = float(header.get("height_mm", subject_height(None)))
            for name in SUBVECTORS:
                setattr(m, f"{name}_", SubVectorModel.from_state(name, header["sub"][name], arrays))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: GIDRM model field or array {str(e).splitlines()[0][:120]} is invalid") from None
        return m


MAX_MODEL_ARRAY_BYTES = 1 << 30  # 1 GiB: the largest array of a model file
_MAX_Q = 32  # latent dimensions a model may have


def _state_specs(name: str, kind: str) -> dict:
    """array key -> (dims, dtype kind) of one sub-vector model's state; dims are numbers or names
    bound on first use (F features, N training frames, q latent dims, S sequences, M inducing
    points, C back-mapping centres: its MSE path has one entry per centre)."""
    g, b = f"{name}.gpdm.", f"{name}.backmap."
    specs = {f"{name}.offset": (("F",), "f"), g + "X": (("N", "q"), "f"), g + "beta": ((2,), "f"),
             g + "alpha": ((4,), "f"), g + "w": (("F",), "f"), g + "mean": (("F",), "f"), g + "Y": (("N", "F"), "f"),
             g + "lengths": (("S",), "i"), b + "centres": (("C", "F"), "f"), b + "centre_index": (("C",), "i"),
             b + "W_D": (("C", "q"), "f"), b + "mse_path": (("C",), "f")}
    if kind == "sparse":
        specs.update({g + "Z": (("M", "q"), "f"), g + "inducing_index": (("M",), "i")})
    return specs


def check_state(header: dict, arrays: dict, where: str) -> None:
    """Check a model file's header fields and arrays before a model is built from them; ValueError
    ``"{where}: ..."`` naming the field or array and what was expected."""
    from scenes.jsonio import integer, number

    h = f"{where}: header"
    params = header.get("params")
    known = set(GIDRM().get_params())
    if not isinstance(params, dict) or set(params) - known:
        raise ValueError(f"{h} field 'params' must be an object with keys among {', '.join(sorted(known))}")
    integer(params, "q", f"{h} params", 1, _MAX_Q) if "q" in params else None
    for key, v in params.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            number(params, key, f"{h} params")
    if params.get("root", "absolute") not in ROOT_MODES:
        raise ValueError(f"{h} params field 'root' must be one of {', '.join(ROOT_MODES)}")
    if not isinstance(header.get("training", []), list):
        raise ValueError(f"{h} field 'training' must be a list")
    if "fps" in header:
        number(header, "fps", h, 1.0, 10000.0)
    if "height_mm" in header:
        number(header, "height_mm", h, 0.0, 1e5, lo_open=True)
    sub = header.get("sub")
    if not isinstance(sub, dict) or not all(isinstance(sub.get(n), dict) for n in SUBVECTORS):
        raise ValueError(f"{h} field 'sub' must be an object with objects {', '.join(SUBVECTORS)}")
    used = set()
    for name in SUBVECTORS:
        meta, w = sub[name], f"{h} sub.{name}"
        lever = number(meta, "lever_mm", w, 0.0, 1e9, lo_open=True)
        mode = meta.get("mode", "absolute")
        if mode not in ROOT_MODES:
            raise ValueError(f"{w} field 'mode' must be one of {', '.join(ROOT_MODES)}, got {mode!r}"[:300])
        number(meta, "scale", w, 0.0, 1e12, lo_open=True)
        gm, bm = meta.get("gpdm"), meta.get("backmap")
        if not isinstance(gm, dict) or not isinstance(bm, dict):
            raise ValueError(f"{w} fields 'gpdm' and 'backmap' must be objects")
        kind = gm.get("kind", "exact")
        if kind not in ("exact", "sparse"):
            raise ValueError(f"{w}.gpdm field 'kind' must be 'exact' or 'sparse', got {kind!r}"[:300])
        dims = {"q": integer(gm, "q", f"{w}.gpdm", 1, _MAX_Q)}
        bound = {"q": f"header field sub.{name}.gpdm.q", "F": f"the {name} sub-vector's {{}} features"}
        for key in ("n_iter", "max_iter", "seed"):
            integer(gm, key, f"{w}.gpdm", 0, 2**63 - 1)
        number(gm, "objective", f"{w}.gpdm")
        number(gm, "kappa", f"{w}.gpdm", 0.0, 1e12)
        if "noise_floor" in gm:
            number(gm, "noise_floor", f"{w}.gpdm", 0.0, 1e6)
        if kind == "sparse":
            integer(gm, "n_inducing", f"{w}.gpdm", 1, 10**7)
        number(bm, "width_", f"{w}.backmap", 0.0, 1e12, lo_open=True)
        number(bm, "epsilon_", f"{w}.backmap", 0.0, 1e12)
        number(bm, "mse_", f"{w}.backmap", 0.0, 1e12)
        for key in ("rel_epsilon", "width_scale"):
            number(bm, key, f"{w}.backmap", 0.0, 1e12)
        sv = SubVectorModel(name, lever, mode)
        dims["F"] = sv.raw_features(np.zeros((1, sv.dim))).shape[1]
        for key, (shape, dkind) in _state_specs(name, kind).items():
            a = arrays.get(key)
            aw = f"{where}: array '{key}'"
            if a is None:
                raise ValueError(f"{where}: missing array '{key}'")
            used.add(key)
            if a.dtype.kind not in (dkind + ("iu" if dkind == "i" else "")):
                raise ValueError(f"{aw} has dtype {a.dtype}, expected {'float64' if dkind == 'f' else 'int64'}")
            if a.ndim != len(shape):
                raise ValueError(f"{aw} has shape {a.shape}, expected {len(shape)} dimensions {shape}")
            for d, n in zip(shape, a.shape):
                if isinstance(d, str) and d not in dims:
                    dims[d], bound[d] = n, f"array '{key}'"
                want = dims[d] if isinstance(d, str) else d
                if n != want or n < 1:
                    by = f" (as {bound[d].format(dims[d])})" if isinstance(d, str) else ""
                    raise ValueError(f"{aw} has shape {a.shape}, expected {tuple(dims.get(x, x) for x in shape)}{by}")
            if dkind == "f" and not np.isfinite(a).all():
                raise ValueError(f"{aw} has non-finite values")
        g = f"{name}.gpdm."
        for key in ("beta", "alpha", "w"):
            if not (arrays[g + key] > 0).all():
                raise ValueError(f"{where}: array '{g + key}' must be positive")
        lengths = arrays[g + "lengths"]
        if (lengths < 1).any() or int(lengths.sum()) != dims["N"]:
            raise ValueError(f"{where}: array '{g}lengths' must be positive and sum to {dims['N']} frames")
        for key in (g + "inducing_index", f"{name}.backmap.centre_index"):
            if key in arrays and key in used and ((arrays[key] < 0) | (arrays[key] >= dims["N"])).any():
                raise ValueError(f"{where}: array '{key}' must hold frame indices in [0, {dims['N']})")
        if integer(bm, "n_train", f"{w}.backmap", 1, 10**9) != dims["N"]:
            raise ValueError(f"{w}.backmap field 'n_train' is {bm['n_train']}, the arrays hold {dims['N']} frames")
    extra = sorted(set(arrays) - used)
    if extra:
        raise ValueError(f"{where}: unexpected array '{extra[0]}' in a GIDRM model")


def gait_period(Y, min_frames: int = 10, max_frames: int | None = None) -> int:
    """Dominant period (frames) of a pose sequence (n, 40) by autocorrelation of the centred pose
    sub-vector: the first local peak at least 0.8 times the highest one (lags >= min_frames)."""
    P = layout.validate_poses(Y)[:, layout.POSE]
    P = P - P.mean(axis=0)
    n = len(P)
    max_frames = max_frames or n // 2
    if max_frames <= min_frames:
        raise ValueError(f"gait_period: need more than {2 * min_frames} frames, got {n}")
    F = np.fft.rfft(P, n=2 * n, axis=0)
    ac = np.fft.irfft(np.abs(F) ** 2, axis=0)[:n].sum(axis=1)
    ac = ac / np.arange(n, 0, -1)  # unbiased
    ac /= ac[0]
    lags = np.arange(1, max_frames + 1)
    seg = ac[lags]
    loc_max = [i for i in range(1, len(seg) - 1) if seg[i] >= seg[i - 1] and seg[i] > seg[i + 1]
               and lags[i] >= min_frames]
    if not loc_max:
        raise ValueError(f"gait_period: no periodic structure found in {n} frames")
    top = max(seg[i] for i in loc_max)
    return int(lags[next(i for i in loc_max if seg[i] >= 0.8 * top)])  # first peak near the highest


def cycle_window(Y, cycles: int = 1, search: tuple[int, int] | None = None, period: int | None = None,
                 stride: int = 1) -> tuple[int, int]:
    """A window [start, stop) of ``cycles`` whole gait cycles whose pose comes back to where it began.

    Searches starts in ``search`` (default: the first period) and stops within +-1/6 period of
    ``start + cycles * period`` (``period`` from :func:`gait_period` by default), both on the ``stride``
    grid the model will be trained on, and returns the pair with the smallest pose gap
    ``|pose[stop] - pose[start]|`` (radians, 34 joint angles). ``stop`` is exclusive: frame ``stop`` is
    the one that repeats frame ``start``.
    """
    Y = layout.validate_poses(Y)
    n = len(Y)
    P = period or gait_period(Y)
    a, b = search if search is not None else (0, P)
    if not (0 <= a < b <= n):
        raise ValueError(f"cycle_window: search range {a}:{b} is outside 0..{n}")
    half = max(1, P // 6)
    best = None
    for start in range(a, b):
        k = np.arange(cycles * P - half, cycles * P + half + 1)
        k = k[k % stride == 0]
        stops = start + k
        stops = stops[stops < n]
        if not len(stops):
            continue
        d = np.linalg.norm(Y[stops, layout.POSE] - Y[start, layout.POSE], axis=1)
        j = int(np.argmin(d))
        if best is None or d[j] < best[0]:
            best = (float(d[j]), start, int(stops[j]))
    if best is None:
        raise ValueError(f"cycle_window: {n} frames are too few for {cycles} cycle(s) of {P} frames")
    return best[1], best[2]
