"""The projection scorer: pose hypotheses (n, 40) scored against observed silhouettes, eq. 1.

``Scorer(body, cameras, resolution=(160, 120), backend="auto")`` poses the body for every
hypothesis (forward kinematics and linear-blend skinning), projects it
into every camera at the scoring resolution (cameras at another resolution are rescaled with
``Camera.scaled``), and counts per view R (observed only), B (model only) and H (both) pixels,
sampling at pixel centres. Backends behind this one interface:

- ``"gl"``: forward kinematics in a compute pass, batched instanced draw with skinning in the
  vertex shader, counts reduced on the GL side: only poses go up, only counts come back (a GPU);
- ``"cpu"``: numba rasteriser counting in the same loop (fast on a CPU-only machine);
- ``"reference"``: pyrender, one render per hypothesis per view (the yardstick; slow);
- ``"auto"``: the fastest of ``cpu`` and ``gl`` on this machine, by a short measurement the first
  time, cached per machine (:mod:`render.backends.auto`).

Every backend implements :class:`render.backends.ScorerBackend` and is listed in
:data:`render.backends.REGISTRY`; the Scorer never branches on a backend's name.
"""
from __future__ import annotations

import numpy as np

from render import backends as _backends
from render import objective as _objective
from scenes import layout


def resolve_backend(backend: str = "auto") -> str:
    """The concrete backend ``backend`` stands for here: itself, or for ``auto`` the fastest one
    measured on this machine (cached; the first call measures for a few seconds)."""
    _backends.check_name(backend)
    if backend != "auto":
        return backend
    from render.backends.auto import choose

    return choose()["backend"]


def _resample_mask(mask: np.ndarray, width: int, height: int, where: str) -> np.ndarray:
    """A boolean mask at (height, width): as is, or area-resampled and thresholded at 1/2."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"{where}: expected a 2-D mask (rows, columns), got shape {m.shape}")
    m = m.astype(bool)
    if m.shape == (height, width):
        return m
    import cv2

    frac = cv2.resize(m.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)
    return frac >= 0.5


def observed_masks(silhouettes, cameras, resolution) -> tuple[np.ndarray, np.ndarray]:
    """One mask (or None) per camera, at any resolution -> masks (Nv, H, W) bool at ``resolution``
    (width, height) and ``valid`` (Nv,): the views with a non-empty mask (see :meth:`Scorer.observe`)."""
    sil = list(silhouettes)
    if len(sil) != len(cameras):
        raise ValueError(f"silhouettes: expected one mask (or None) per camera, {len(cameras)} in all, "
                         f"got {len(sil)}")
    w, h = resolution
    masks = np.zeros((len(cameras), h, w), bool)
    for k, m in enumerate(sil):
        if m is not None:
            masks[k] = _resample_mask(m, w, h, f"silhouettes[{k}] ({cameras[k].name})")
    return masks, masks.reshape(len(cameras), -1).any(axis=1)


class Scorer:
    """Score pose hypotheses against one frame's silhouettes (one mask per camera).

    ``resolution`` (width, height) px is the scoring resolution; ``S``, ``alpha`` the constants of
    eq. 1; ``near``/``far`` (mm) the clip planes; extra keyword arguments go to the backend (e.g.
    ``max_batch`` for ``gl``, ``threads`` for ``cpu``, ``sample_offset`` for ``reference``).
    """

    def __init__(self, body, cameras, resolution=(160, 120), backend: str = "auto", S: float = 100.0,
                 alpha: float = 0.5, near: float = 100.0, far: float = 20000.0, **options):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("cameras: expected at least one camera")
        try:
            w, h = (int(x) for x in resolution)
        except (TypeError, ValueError):
            raise ValueError(f"resolution: expected (width, height) in px, got {resolution!r}") from None
        if w <= 0 or h <= 0:
            raise ValueError(f"resolution: expected positive (width, height) in px, got {resolution!r}")
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha: expected a number in [0, 1], got {alpha}")
        self.body = body
        self.cameras = [c if c.resolution == (w, h) else c.scaled(w, h) for c in cameras]
        self.resolution = (w, h)
        self.S, self.alpha = float(S), float(alpha)
        self.backend_name = resolve_backend(backend)
        cls = _backends.backend_class(self.backend_name)
        self._backend: _backends.ScorerBackend = cls(body, self.cameras, near=near, far=far, **options)
        self.valid = np.zeros(len(self.cameras), bool)

    @property
    def backend(self) -> "_backends.ScorerBackend":
        """The backend object (e.g. ``GlBackend.profile`` for benchmarks)."""
        return self._backend

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def observe(self, silhouettes) -> None:
        """Set the observed masks: one per camera, each (H, W) bool at any resolution, or None.

        Masks at another resolution than the scorer's are area-resampled (a pixel is set when at
        least half of it is covered). A camera with no mask or an empty one is left out of F.
        """
        masks, self.valid = observed_masks(silhouettes, self.cameras, self.resolution)
        self._backend.set_observed(masks)

    def counts(self, Y) -> np.ndarray:
        """R, B, H pixel counts (n, Nv, 3) int64 for hypotheses Y (n, 40) (or one pose (40,))."""
        Y = layout.validate_poses(Y, "hypotheses")
        if len(Y) == 0:
            return np.zeros((0, self.n_views, 3), np.int64)
        return self._backend.counts(Y)

    def score(self, Y) -> np.ndarray:
        """F (eq. 1) per hypothesis, (n,) in [-S, 0], 0 best. Needs at least one observed view."""
        if not self.valid.any():
            raise ValueError("observations: no camera has a non-empty silhouette; call observe() with at least one")
        return _objective.objective(self.counts(Y), self.valid, self.S, self.alpha)

    def silhouettes(self, Y) -> np.ndarray:
        """The model masks (n, Nv, H, W) bool exactly as this backend rasterises them (diagnostics)."""
        Y = layout.validate_poses(Y, "hypotheses")
        w, h = self.resolution
        if len(Y) == 0:
            return np.zeros((0, self.n_views, h, w), bool)
        return self._backend.silhouettes(Y)

    def release(self) -> None:
        """Free the backend's GL objects / worker process; the scorer is unusable afterwards."""
        if self._backend is not None:
            self._backend.release()
            self._backend = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def __del__(self):
        try:
            self.release()
        except Exception:
            pass
