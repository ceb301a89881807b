"""Trackers behind one small interface: ``init(y0)``, ``step(observation) -> y (40,)``, ``evaluations``.

``observation`` is one binary silhouette per camera (a list, or an array (C, H, W)); a camera with
``None`` or an empty mask is left out of the objective (the scorer's rule). Every tracker scores with
the same :class:`render.Scorer` objective F (eq. 1) so that comparisons run at an equal evaluation budget.

- :class:`GIDRMBOTracker`: the paper's method: manifold Boltzmann search in the GIDRM latent space of
  the root sub-vector, then of the pose sub-vector (the root already updated, spec **[reading]**),
  then a small Gaussian fine-tuning in the full 40-d space (eq. 23).
- :class:`ParticleFilter`: the bootstrap (SIR) baseline with Gaussian random-walk dynamics and the
  likelihood ``exp(F / T)``.
"""
from __future__ import annotations

import numpy as np

from estimator import resampling
from estimator.mbo import MBOParams, mbo_search
from scenes import layout


def default_sigma(root_mm: float = 15.0, root_rad: float = 0.03, joint_rad: float = 0.05) -> np.ndarray:
    """Per-DOF standard deviations (40,) in mm and radians."""
    s = np.full(layout.STATE_DIM, joint_rad)
    s[layout.ROOT_POS] = root_mm
    s[layout.ROOT_ROT] = root_rad
    return s


class _Tracker:
    def __init__(self, scorer, seed: int = 0):
        self.scorer = scorer
        self.seed = seed

    def init(self, y0) -> None:
        """Start from a known pose (frame 0 from ground truth, as in the paper)."""
        self.y_ = layout.validate_poses(y0, where="init: y0")[0].copy()
        self.rng_ = np.random.default_rng(self.seed)
        self.evaluations = 0
        self.history_: list[dict] = []

    def _score(self, Y) -> np.ndarray:
        Y = np.atleast_2d(Y)
        self.evaluations += len(Y)
        return np.asarray(self.scorer.score(Y), dtype=np.float64)


class GIDRMBOTracker(_Tracker):
    """GIDRMBO (spec section 3). ``model`` is a fitted :class:`estimator.gidrm.GIDRM`.

    ``h_bar`` fine-tuning samples from ``N(y*, diag(sigma_fine^2))`` (eq. 23).
    """

    def __init__(self, model, scorer, params: MBOParams = MBOParams(), h_bar: int = 16,
                 sigma_fine: np.ndarray | None = None, seed: int = 0):
        super().__init__(scorer, seed)
        self.model, self.params, self.h_bar = model, params, h_bar
        self.sigma_fine = default_sigma(8.0, 0.015, 0.02) if sigma_fine is None else np.asarray(sigma_fine)

    @property
    def evaluations_per_frame(self) -> int:
        return 2 * self.params.evaluations_per_call() - 1 + self.h_bar

    def step(self, observation) -> np.ndarray:
        self.scorer.observe(observation)
        y = self.y_.copy()
        F_y = None
        for sub in (self.model.root_, self.model.pose_):
            sl = sub.slice

            def objective(Ys, sl=sl):
                Yfull = np.repeat(y[None], len(Ys), axis=0)
                Yfull[:, sl] = Ys
                return self._score(Yfull)

            y[sl], F_y, _ = mbo_search(objective, sub.inverse_transform, sub.transform, sub.X_, y[sl],
                                       self.params, self.rng_, F_prev=F_y)
        if self.h_bar:
            samples = y + self.rng_.normal(size=(self.h_bar, layout.STATE_DIM)) * self.sigma_fine
            samples[:, layout.YAW] = layout.wrap_angle(samples[:, layout.YAW])
            Fs = self._score(samples)
            j = int(np.argmax(Fs))
            if Fs[j] > F_y:
                y, F_y = samples[j], float(Fs[j])
        self.y_ = y
        self.history_.append({"F": float(F_y), "evaluations": self.evaluations})
        return y.copy()


class ParticleFilter(_Tracker):
    """Bootstrap particle filter (SIR) in the full 40-d space.

    ``n_particles`` evaluations per frame; dynamics ``y_t = y_{t-1} + N(0, diag(sigma^2))`` clipped to
    the joint limits; weights ``exp(F / temperature)``; the estimate is the weighted mean (yaw by a
    circular mean) or, with ``estimate='best'``, the best particle.
    """

    def __init__(self, scorer, n_particles: int = 150, sigma: np.ndarray | None = None, temperature: float = 2.0,
                 estimate: str = "mean", scheme: str = "systematic", seed: int = 0):
        super().__init__(scorer, seed)
        if estimate not in ("mean", "best"):
            raise ValueError(f"estimate: expected 'mean' or 'best', got {estimate!r}")
        self.n_particles, self.temperature, self.estimate = n_particles, temperature, estimate
        # default diffusion measured on the demo walk at 30 fps (1.3 m/s = 43 mm/frame): 15 mm/0.05 rad
        # lost the body (560 mm), 40 mm/0.05/0.08 rad tracked best (144 mm) among those tried
        self.sigma = default_sigma(40.0, 0.05, 0.08) if sigma is None else np.asarray(sigma)
        self.resample = resampling.SCHEMES[scheme]

    @property
    def evaluations_per_frame(self) -> int:
        return self.n_particles

    def init(self, y0) -> None:
        super().init(y0)
        self.particles_ = np.repeat(self.y_[None], self.n_particles, axis=0)

    def step(self, observation) -> np.ndarray:
        self.scorer.observe(observation)
        P = self.particles_ + self.rng_.normal(size=self.particles_.shape) * self.sigma
        P = layout.clip_to_limits(P)
        F = self._score(P)
        W = resampling.normalise_log_weights(F / self.temperature)
        if self.estimate == "best":
            y = P[int(np.argmax(F))].copy()
        else:
            y = W @ P
            y[layout.YAW] = np.arctan2(W @ np.sin(P[:, layout.YAW]), W @ np.cos(P[:, layout.YAW]))
        self.particles_ = P[self.resample(W, self.rng_)]
        self.y_ = y
        self.history_.append({"F": float(F.max()), "ess": resampling.effective_sample_size(W),
                              "evaluations": self.evaluations})
        return y.copy()


TRACKERS = {"gidrmbo": GIDRMBOTracker, "pf": ParticleFilter}
