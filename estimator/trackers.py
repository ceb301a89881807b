"""Trackers behind one small interface: ``init(y0)``, ``step(observation) -> y (40,)``, ``evaluations``.

``observation`` is one binary silhouette per camera (a list, or an array (C, H, W)); a camera with
``None`` or an empty mask is left out of the objective (the scorer's rule). Every tracker scores with
the same :class:`render.Scorer` objective F (eq. 1) so that comparisons run at an equal evaluation budget.

- :class:`GIDRMBOTracker`: the paper's method: manifold Boltzmann search in the GIDRM latent space of
  the root sub-vector, then of the pose sub-vector (the root already updated, spec **[reading]**),
  then a small Gaussian fine-tuning in the full 40-d space (eq. 23).
- :class:`ParticleFilter`: the bootstrap (SIR) baseline with Gaussian random-walk dynamics and the
  likelihood ``exp(F / T)``; :class:`AnnealedParticleFilter` and :class:`GaussianParticleFilter`.

:data:`TRACKERS` names every tracker a command line can ask for (the baselines also with a
constant-velocity motion model, ``-cv``); :func:`make_tracker` builds one at an evaluation budget.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from estimator import resampling
from estimator.local_search import coordinate_ascent
from render.scorer import observed_masks
from scenes import rootmotion
from estimator.mbo import MBOParams, mbo_search
from scenes import layout


def default_sigma(root_mm: float = 15.0, root_rad: float = 0.03, joint_rad: float = 0.05) -> np.ndarray:
    """Per-DOF standard deviations (40,) in mm and radians."""
    s = np.full(layout.STATE_DIM, joint_rad)
    s[layout.ROOT_POS] = root_mm
    s[layout.ROOT_ROT] = root_rad
    return s


class _Tracker(ABC):
    def __init__(self, scorer, seed: int = 0):
        self.scorer = scorer
        self.seed = seed

    def init(self, y0) -> None:
        """Start from a known pose (frame 0 from ground truth, as in the paper)."""
        self.y_ = layout.validate_poses(y0, where="init: y0")[0].copy()
        self.rng_ = np.random.default_rng(self.seed)
        self.evaluations = 0
        self.history_: list[dict] = []
        self.y_prev_ = None  # the estimate before the last one (the constant-velocity models' memory)

    def step(self, observation) -> np.ndarray:
        """Estimate the pose (40,) of the next frame from its silhouettes (one mask or None per camera).

        A frame where no camera sees anything (all blocked) costs no evaluation: the tracker coasts
        (:meth:`_coast`) and the frame is marked ``observed: False`` in ``history_``.
        """
        self.scorer.observe(observation)
        prev = self.y_.copy()
        if not self.scorer.valid.any():
            y = self._coast()
            self.y_ = y
            self.history_.append({"F": None, "evaluations": self.evaluations, "observed": False})
        else:
            y = self._update()
        self.y_prev_ = prev
        return y.copy()

    def _coast(self) -> np.ndarray:
        """The estimate of a frame without observations: the last one (subclasses predict)."""
        return self.y_.copy()

    def _diffuse(self, P: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """The baselines' dynamics: P + drift + N(0, diag(sigma^2)), clipped to the limits."""
        return layout.clip_to_limits(P + self._drift() + self.rng_.normal(size=P.shape) * sigma)

    def _drift(self) -> np.ndarray:
        """The deterministic part of the baselines' motion model (40,): zero for the random walk
        (``motion='rw'``); for constant velocity (``motion='cv'``) ``velocity_gain`` times the last
        change of the estimate, y_t-1 - y_t-2 (yaw wrapped), zero until two estimates exist."""
        if getattr(self, "motion", "rw") == "rw" or self.y_prev_ is None:
            return np.zeros(layout.STATE_DIM)
        d = self.y_ - self.y_prev_
        d[layout.YAW] = layout.wrap_angle(d[layout.YAW])
        if self.velocity_dofs == "root":
            d[6:] = 0.0
        return self.velocity_gain * d

    @abstractmethod
    def _update(self) -> np.ndarray:
        """One frame's estimate (40,) once ``scorer.observe`` has set a non-empty observation."""

    def _score(self, Y) -> np.ndarray:
        Y = np.atleast_2d(Y)
        self.evaluations += len(Y)
        return np.asarray(self.scorer.score(Y), dtype=np.float64)


def turned_around(y) -> np.ndarray:
    """The pose (40,) whose silhouettes look most like y's from the other side: turned by pi about the
    vertical through the pelvis, legs and arms swapped (:func:`scenes.layout.mirror`). Front and back of a
    standing body are told apart mostly by its feet and bent elbows."""
    out = layout.mirror(y)
    out[layout.YAW] += np.pi
    return layout.clip_to_limits(out)


class GIDRMBOTracker(_Tracker):
    """GIDRMBO (spec section 3). ``model`` is a fitted :class:`estimator.gidrm.GIDRM`.

    ``h_bar`` fine-tuning samples from ``N(y*, diag(sigma_fine^2))`` (eq. 23).

    With a relative root (the model's default, :mod:`scenes.rootmotion`) the root search runs over
    root *motion*: a latent point maps to the step from the previous estimate (velocity in its heading
    frame, vertical velocity, yaw rate, pitch, roll), integrated over ``1 / fps`` s (``fps``: the data's frame rate,
    default the model's) for the scorer body's pelvis height. The search starts from the latent of the
    last step, g(motion from y_t-2 to y_t-1); at the first frame, where that is unknown, from the root
    latent of the training frame whose pose is nearest y0's (the same gait phase). After the root search,
    ``h_root`` samples of the root's position, height and yaw alone (``sigma_root``: 15, 10 mm, 0.03 rad) are the
    free correction of place and heading that the manifold does not give.

    ``anchor``: the training frame the linear search is centred on: "data" (default) the frame whose
    sub-vector values are nearest the previous estimate's; "latent" the paper's eq. 15, the training
    latent nearest g(previous estimate). Measured on walk-1..3 (3 seeds, a model of one cycle per real
    walking take): 34.1 vs 35.0 mm mean; with 8 training cycles 59 vs 86 mm on walk-1.
    Defaults h_root = h_bar = 8 (149 evaluations per frame in all, as before): walk-1..3 35.0 mm mean,
    85 mm worst frame, against 56.4 / 342 mm with 16 fine-tuning samples and no root-only ones.

    ``swap_check`` (default on): the first of the ``h_bar`` fine-tuning samples is the estimate's
    left/right swap (:func:`scenes.layout.mirror`: legs and arms exchanged, the root kept), so a track
    whose legs went the wrong way round is put right as soon as the silhouettes prefer the other way.
    Measured with re-starts on: the legs right way round on the ambiguous frames of walk-1..3 (8 seeds)
    94.3 -> 97.5 %; walk-1..3 and jog-1..2 (12 seeds) 33.4 -> 33.2 mm and 84.2 -> 86.4 mm (seed noise).

    ``turn_check`` (default off; on in :class:`estimator.activities.MultiActivityTracker`): the next
    fine-tuning sample is the estimate turned around (:func:`turned_around`), so a body that a re-start put
    facing backwards is turned back as soon as the silhouettes prefer it. Standing or turning on the spot,
    front and back differ only in the feet and elbows: on the `mixed` scene one run of 36 stood facing
    backwards after a re-start (F -9 against -2 the right way round) until it jogged away, 133.9 mm.

    ``style_frames`` (default 0 here: off; the CLI and experiments use :data:`STYLE_FRAMES`): after that many
    tracked frames that every camera sees, fit the subject's *style*, a constant offset of the joints in
    :data:`STYLE_DOFS` (torso lean, shoulders, elbows) added to every pose the manifold gives from then on: a
    cyclic coordinate search (steps 0.08 rad halving to 0.02) that maximises the mean F of those frames'
    estimates plus the offset, each against its own silhouettes. Frames with a view missing are left out
    (from near-monocular frames the offset made the legs swap: Experiment B 99 -> 91 %). It costs 500-1,100
    evaluations once, counted in ``evaluations``. Measured on jog-1..2 (truth S1, 10 seeds, a model of
    another subject's jog): 85.8 -> 64.9 mm at 10 frames (68.3 at 6); walk-1..3 with a model of the same
    actor's other takes (6 seeds): 34.5 -> 37.3 mm.

    ``predict_pose`` (default on): each frame starts from the pose the learned dynamics predict for it,
    f(mean GPDM step from g(previous pose)) plus the style, instead of the previous frame's pose. The root
    search scores the new place with that pose, and the pose search takes it as its previous estimate
    (eq. 22, and the latent point it tries), its linear search still centred on the previous pose's training
    frame. With the previous pose the root search judged a new place by a body one frame behind: on a jog at
    2.8 m/s the estimate trailed the truth by 20-66 mm all along. Measured (truth S1, style fit on): jog-1..2
    over 20 seeds 68.3 -> 57.0 mm, walk-1..3 over 12 seeds 37.3 -> 31.1 mm.

    ``keep_previous=False`` drops eq. 22 from both manifold searches: each returns the manifold's own best
    point even when the previous estimate scores higher (how :mod:`estimator.activities` asks how well a
    manifold explains a frame); it also saves one evaluation per search.
    """

    def __init__(self, model, scorer, params: MBOParams = MBOParams(), h_bar: int = 8,
                 sigma_fine: np.ndarray | None = None, seed: int = 0, fps: float | None = None,
                 h_root: int = 8, sigma_root: np.ndarray | None = None, anchor: str = "data",
                 keep_previous: bool = True, swap_check: bool = True, style_frames: int = 0,
                 predict_pose: bool = True, turn_check: bool = False):
        super().__init__(scorer, seed)
        self.swap_check, self.predict_pose, self.turn_check = bool(swap_check), bool(predict_pose), bool(turn_check)
        self.style_frames = int(style_frames)
        if self.style_frames < 0:
            raise ValueError(f"style_frames: expected a number of frames >= 0, got {style_frames}")
        self.keep_previous = bool(keep_previous)  # False: no eq. 22 (a probe of the manifold's own best fit)
        if anchor not in ("data", "latent"):
            raise ValueError(f"anchor: expected 'data' or 'latent', got {anchor!r}")
        self.h_root, self.anchor = int(h_root), anchor
        if sigma_root is None:
            sigma_root = np.zeros(layout.STATE_DIM)
            sigma_root[[0, 1]], sigma_root[2], sigma_root[layout.YAW] = 15.0, ROOT_Z_SIGMA, 0.03
        self.sigma_root = np.asarray(sigma_root, dtype=np.float64)
        self.model, self.params, self.h_bar = model, params, h_bar
        self.sigma_fine = default_sigma(8.0, 0.015, 0.02) if sigma_fine is None else np.asarray(sigma_fine)
        self.fps = float(fps or getattr(model, "fps_", 30.0))
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps: expected a positive frame rate, got {fps}")

    @property
    def evaluations_per_frame(self) -> int:
        return 2 * self.params.evaluations_per_call() - (1 if self.keep_previous else 2) + self.h_bar + self.h_root

    def _refine(self, y: np.ndarray, F_y: float, n: int, sigma: np.ndarray, swap: bool = False,
                turn: bool = False) -> tuple[np.ndarray, float, bool]:
        """Best of y and n samples from N(y, diag(sigma^2)) (clipped to the limits); with ``swap`` the
        first of the n is y's left/right mirror instead (legs and arms swapped, the root kept), with
        ``turn`` the next one y turned around (:func:`turned_around`). Returns the pose, its F and whether
        the turned-around sample won."""
        samples = layout.clip_to_limits(y + self.rng_.normal(size=(n, layout.STATE_DIM)) * sigma)
        k_turn = int(bool(swap)) if turn and n > int(bool(swap)) else None
        if swap and n:
            samples[0] = layout.mirror(y)
        if k_turn is not None:
            samples[k_turn] = turned_around(y)
        Fs = self._score(samples)
        j = int(np.argmax(Fs))
        if Fs[j] > F_y:
            return samples[j], float(Fs[j]), j == k_turn
        return y, F_y, False

    @property
    def _relative(self) -> bool:
        return self.model.root_.relative

    @property
    def _height_mm(self) -> float:
        return float(self.scorer.body.skeleton.subject.standing_pelvis_height)

    def init(self, y0) -> None:
        super().init(y0)
        if not getattr(self, "_resuming", False):  # a new track: no style yet (a re-start keeps it)
            self.style_, self.style_record_, self._style_frames = None, None, []
        if self._relative:
            pose, root = self.model.pose_, self.model.root_
            if self.anchor == "data":
                i = pose.nearest_frame(self.y_[pose.slice])
            else:
                i = int(np.argmin(np.linalg.norm(pose.X_ - pose.transform(self.y_[pose.slice]), axis=1)))
            i = min(i, len(root.X_) - 1)
            self.x_step_ = root.X_[i].copy()
            self.m_step_ = root.from_features(root.training_features_[i:i + 1])[0]

    # hook for estimator.initialise / estimator.activities (re-starts, activity switches)
    def resume(self, y, y_before=None) -> None:
        """Go on from the estimate ``y`` (40,) mid-track, keeping the evaluation count, history and random
        stream: as :meth:`init`, or, given the estimate before it ``y_before``, with the root search centred
        on the latent of the step ``y_before -> y``."""
        evaluations, history, rng = self.evaluations, self.history_, self.rng_
        self._resuming = True
        try:
            self.init(y)
        finally:
            self._resuming = False
        self.evaluations, self.history_, self.rng_ = evaluations, history, rng
        if y_before is not None:
            self.y_prev_ = layout.validate_poses(y_before, where="resume: y_before")[0].copy()
            if self._relative:
                self._observe_step(self.y_prev_[layout.ROOT], self.y_[layout.ROOT])

    def _root_step(self, root_prev: np.ndarray):
        """f of the relative root: latent steps (m, q) -> roots (m, 6) of the next frame from ``root_prev``."""
        h, dt, sub = self._height_mm, 1.0 / self.fps, self.model.root_
        return lambda X: rootmotion.integrate(root_prev, np.atleast_2d(sub.inverse_transform(np.atleast_2d(X))),
                                              dt, h)

    def _observe_step(self, root_prev: np.ndarray, root_now: np.ndarray) -> None:
        """The latent of the step just made (g of its root motion): the next linear search's centre."""
        M = rootmotion.root_motion(np.vstack([root_prev, root_now]), self.fps, self._height_mm)[1]
        self.m_step_ = M
        self.x_step_ = self.model.root_.transform(M)

    def _coast(self) -> np.ndarray:
        """Without observations, follow the learned dynamics: x_t+1 = mean GPDM step from g(y_t),
        per sub-vector, mapped back through f (what the latent model knows of the motion)."""
        y = self.y_.copy()
        for sub in (self.model.root_, self.model.pose_):
            if sub.relative:
                self.x_step_ = np.atleast_2d(sub.next_latent(np.atleast_2d(self.x_step_)))[0]
                self.m_step_ = sub.inverse_transform(self.x_step_)
                y[sub.slice] = self._root_step(self.y_[sub.slice])(self.x_step_)[0]
                continue
            x = np.atleast_2d(sub.transform(y[sub.slice]))
            y[sub.slice] = np.atleast_2d(sub.inverse_transform(sub.next_latent(x)))[0]
        return y

    def _predicted_pose(self, y: np.ndarray) -> np.ndarray:
        """The pose sub-vector the pose GPDM predicts one frame after ``y``'s: f(mean step from g(pose)), with
        the style carried (see ``predict_pose``)."""
        sub = self.model.pose_
        style = 0.0 if self.style_ is None else self.style_
        x = np.atleast_2d(sub.transform(y[sub.slice] - style))
        y_next = np.atleast_2d(sub.inverse_transform(sub.next_latent(x)))[0] + style
        return np.clip(y_next, layout.LOWER[sub.slice], layout.UPPER[sub.slice])

    def _update(self) -> np.ndarray:
        y = self.y_.copy()
        F_y = None
        pose = self.model.pose_
        i_pose = None  # the pose's linear search centre: the previous pose's training frame
        if self.anchor == "data" and not pose.relative:
            i_pose = pose.nearest_frame(y[pose.slice] if self.style_ is None else y[pose.slice] - self.style_)
        if self.predict_pose and not pose.relative:
            y[pose.slice] = self._predicted_pose(y)
        for sub in (self.model.root_, self.model.pose_):
            sl = sub.slice

            def objective(Ys, sl=sl):
                Yfull = np.repeat(y[None], len(Ys), axis=0)
                Yfull[:, sl] = Ys
                return self._score(Yfull)

            f, g, x_prev, i_star = sub.inverse_transform, sub.transform, None, None
            style = self.style_ if sub.name == "pose" else None
            if style is not None:  # the manifold's poses plus the subject's style (and back)
                f = lambda X, f0=sub.inverse_transform, d=style: f0(X) + d
                g = lambda Y, g0=sub.transform, d=style: g0(np.asarray(Y) - d)
            if sub.relative:
                f, x_prev = self._root_step(self.y_[sl]), self.x_step_
            if self.anchor == "data":
                i_star = sub.nearest_frame(self.m_step_) if sub.relative else i_pose
            y[sl], F_y, _ = mbo_search(objective, f, g, sub.X_, y[sl],
                                       self.params, self.rng_, F_prev=F_y if self.keep_previous else -np.inf,
                                       lengths=sub.lengths_,
                                       cyclic=sub.gpdm_.cyclic, x_prev=x_prev, i_star=i_star)
            if sub.name == "root" and self.h_root:  # the free correction of place and heading
                y, F_y, _ = self._refine(y, F_y, self.h_root, self.sigma_root)
        turned = False
        if self.h_bar:
            y, F_y, turned = self._refine(y, F_y, self.h_bar, self.sigma_fine, swap=self.swap_check,
                                          turn=self.turn_check)
        if self._relative:  # after a turn-around the step is from the previous estimate turned around too
            prev = turned_around(self.y_) if turned else self.y_
            self._observe_step(prev[layout.ROOT], y[layout.ROOT])
        self.y_ = y
        self.history_.append({"F": float(F_y), "evaluations": self.evaluations})
        if self.style_frames and self.style_ is None and self.scorer.valid.all():  # frames every camera sees
            # kept at the scorer's resolution: the fit observes each frame again for every offset it tries
            masks, _ = observed_masks(self._observation, self.scorer.cameras, self.scorer.resolution)
            self._style_frames.append((list(masks), y.copy()))
            if len(self._style_frames) >= self.style_frames:
                y = self._fit_style()
        return y.copy()

    def step(self, observation) -> np.ndarray:
        self._observation = list(observation)
        return super().step(observation)

    def _fit_style(self) -> np.ndarray:
        """Fit the style offset to the frames kept so far (see the class docstring); the current estimate
        takes it on. Returns the estimate."""
        frames, pose = self._style_frames, self.model.pose_
        dofs = [layout.index(n) for n in STYLE_DOFS]

        def mean_F(delta):
            tot = 0.0
            for obs, y in frames:
                self.scorer.observe(obs)
                tot += float(self._score((y + delta)[None])[0]) if self.scorer.valid.any() else 0.0
            return tot / len(frames)

        def with_offset(v):
            d = np.zeros(layout.STATE_DIM)
            d[dofs] = v
            return d

        before = self.evaluations
        x, best, F0 = coordinate_ascent(lambda v: mean_F(with_offset(v)), np.zeros(len(dofs)), STYLE_STEP,
                                        STYLE_MIN_STEP)
        delta = with_offset(x)
        self.scorer.observe(self._observation)  # the current frame again
        self.style_ = delta[pose.slice].copy()
        self.y_ = layout.clip_to_limits(self.y_ + delta)
        self.style_record_ = {"frame_count": len(frames), "F_before": F0, "F_after": best,
                              "evaluations": int(self.evaluations - before),
                              "offset_deg": {n: float(np.degrees(delta[layout.index(n)])) for n in STYLE_DOFS}}
        self.history_[-1]["style"] = self.style_record_
        self._style_frames = []
        return self.y_.copy()


class ParticleFilter(_Tracker):
    """Bootstrap particle filter (SIR) in the full 40-d space.

    ``n_particles`` evaluations per frame; dynamics ``y_t = y_{t-1} + N(0, diag(sigma^2))`` clipped to
    the joint limits; weights ``exp(F / temperature)``; the estimate is the weighted mean (yaw by a
    circular mean) or, with ``estimate='best'``, the best particle.
    """

    def __init__(self, scorer, n_particles: int = 150, sigma: np.ndarray | None = None, temperature: float = 2.0,
                 estimate: str = "mean", scheme: str = "systematic", seed: int = 0, motion: str = "rw",
                 velocity_gain: float = 1.0, velocity_dofs: str = "all"):
        super().__init__(scorer, seed)
        _set_motion(self, motion, velocity_gain, velocity_dofs)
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

    def _coast(self) -> np.ndarray:
        """No observation: predict only (the particles diffuse, unweighted); estimate = their mean."""
        self.particles_ = self._diffuse(self.particles_, self.sigma)
        return _weighted_mean(self.particles_, np.full(len(self.particles_), 1.0 / len(self.particles_)))

    def _update(self) -> np.ndarray:
        P = self._diffuse(self.particles_, self.sigma)
        F = self._score(P)
        W = resampling.normalise_log_weights(F / self.temperature)
        if self.estimate == "best":
            y = P[int(np.argmax(F))].copy()
        else:
            y = _weighted_mean(P, W)
        self.particles_ = P[self.resample(W, self.rng_)]
        self.y_ = y
        self.history_.append({"F": float(F.max()), "ess": resampling.effective_sample_size(W),
                              "evaluations": self.evaluations})
        return y.copy()


# the style offset's joints (GIDRMBOTracker style_frames) and its coordinate search's steps (rad)
STYLE_DOFS = ("torso.flexion", "l_shoulder.abduction", "r_shoulder.abduction", "l_shoulder.flexion",
              "r_shoulder.flexion", "l_elbow.flexion", "r_elbow.flexion")
STYLE_STEP, STYLE_MIN_STEP = 0.08, 0.02
STYLE_FRAMES = 10  # the frames the style is fitted to (estimate / experiment default; 6 gave 68.3 mm on the jogs)
MOTION_MODELS = ("rw", "cv")
ROOT_Z_SIGMA = 10.0  # mm: the root-only correction's height step (see scenes.rootmotion)


def _set_motion(tracker, motion: str, velocity_gain: float, velocity_dofs: str = "all") -> None:
    """Validate and set a baseline's motion model: 'rw' random walk, 'cv' constant velocity."""
    if motion not in MOTION_MODELS:
        raise ValueError(f"motion: expected one of {', '.join(MOTION_MODELS)}, got {motion!r}")
    if not (np.isfinite(velocity_gain) and 0.0 <= velocity_gain <= 2.0):
        raise ValueError(f"velocity_gain: expected a number in [0, 2], got {velocity_gain}")
    tracker.motion, tracker.velocity_gain = motion, float(velocity_gain)
    if velocity_dofs not in ("all", "root"):
        raise ValueError(f"velocity_dofs: expected 'all' or 'root', got {velocity_dofs!r}")
    tracker.velocity_dofs = velocity_dofs


# ----------------------------------------------------------------------------------------------------
# The two other baselines of the paper (section 4): annealed PF and Gaussian PF.

def _weighted_mean(P: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Weighted mean of poses (n, 40) with weights W (n,) summing to 1; yaw by a circular mean."""
    y = W @ P
    y[layout.YAW] = np.arctan2(W @ np.sin(P[:, layout.YAW]), W @ np.cos(P[:, layout.YAW]))
    return y


def survival_rate(F, beta: float) -> float:
    """Deutscher's particle survival rate ``ESS / N`` of the weights ``exp(beta F)``, in [1/N, 1]."""
    W = resampling.normalise_log_weights(beta * np.asarray(F, dtype=np.float64))
    return resampling.effective_sample_size(W) / len(W)


def annealing_beta(F, target: float = 0.5, beta_min: float = 0.0, beta_max: float = 1e4, iters: int = 50) -> float:
    """The β >= ``beta_min`` at which the weights ``exp(β F)`` have survival rate ``target`` (0 < target < 1).

    Deutscher & Reid's adaptive annealing rate: bisection in log β (the survival rate falls as β rises).
    Returns ``beta_min`` when the rate is already at or below ``target`` there (so a schedule built
    from successive layers never goes down) or when all F are equal (no beta changes the weights),
    ``beta_max`` when even that leaves more survivors. ``F`` in units of the objective (F in [-100, 0]), β in 1/F units.
    """
    if not 0.0 < target < 1.0:
        raise ValueError(f"target: expected a survival rate in (0, 1), got {target}")
    F = np.asarray(F, dtype=np.float64)
    if np.ptp(F) == 0:  # every weight equal whatever beta: do not lock later layers at beta_max
        return float(beta_min)
    if survival_rate(F, beta_min) <= target:
        return float(beta_min)
    if survival_rate(F, beta_max) > target:
        return float(beta_max)
    lo, hi = max(beta_min, 1e-9), beta_max
    if survival_rate(F, lo) <= target:
        return float(lo)
    for _ in range(iters):
        mid = np.sqrt(lo * hi)
        if survival_rate(F, mid) > target:
            lo = mid
        else:
            hi = mid
    return float(np.sqrt(lo * hi))


def annealing_schedule(F_layers, target: float = 0.5) -> np.ndarray:
    """β_1 <= ... <= β_M for the F values of successive layers (a list of (n_m,) arrays): each layer's
    :func:`annealing_beta`, never below the previous layer's β."""
    betas, b = [], 0.0
    for F in F_layers:
        b = annealing_beta(F, target, beta_min=b)
        betas.append(b)
    return np.array(betas)


def layer_sizes(budget: int, layers: int) -> np.ndarray:
    """Particles per layer that spend exactly ``budget`` evaluations: ``budget // layers`` each, the
    first ``budget % layers`` layers one more."""
    if layers < 1 or budget < 2 * layers:
        raise ValueError(f"--budget: expected at least 2 particles per layer ({2 * layers} for {layers} layers), "
                         f"got {budget}")
    return budget // layers + (np.arange(layers) < budget % layers).astype(np.int64)


def _weighted_std(P: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Per-DOF weighted standard deviation (40,) of poses (n, 40); yaw from wrapped deviations."""
    D = P - _weighted_mean(P, W)
    D[:, layout.YAW] = layout.wrap_angle(D[:, layout.YAW])
    return np.sqrt(W @ (D * D))


class AnnealedParticleFilter(_Tracker):
    """Annealed particle filter (Deutscher, Blake & Reid 2000; Deutscher & Reid 2005) in the full 40-d space.

    Each frame runs ``layers`` (M) layers; layer m diffuses its particles, scores them, weights them by
    ``exp(β_m F)`` with β_m from :func:`annealing_beta` (survival rate ``survival``, Deutscher's α,
    β never decreasing within a frame) and resamples into the next layer. Diffusion: layer 1 is the
    dynamics, a random walk ``N(0, diag(sigma^2))``; layer m > 1 uses, with ``diffusion='set'``,
    ``shrink`` x the per-DOF weighted std of the previous layer's particle set (Deutscher & Reid 2005:
    the noise follows the particle covariance), floored at ``sigma_min``; with ``diffusion='geometric'``,
    ``sigma * shrink**(m-1)``. Every particle is clipped to the joint limits (yaw wrapped). The estimate
    is the weighted mean of the last layer (yaw by a circular mean) or, with ``estimate='best'``, its best
    particle. ``n_particles``: an int (every layer) or one count per layer (:func:`layer_sizes` spends an
    exact budget); evaluations per frame = their sum.

    Defaults measured on ``gidrmbo generate --scene walk-loop --frames 50 --fps 30 --seed 1`` at a budget
    of 149 (layers 30/30/30/30/29), cpu scorer at 160x120, mean 15-marker error over seeds 0-2: a sweep of
    sigma in {0.5, 1, 1.5} x the PF's (40 mm, 0.05 rad root, 0.08 rad joints), survival in {0.3, 0.5, 0.7}
    and diffusion in {set 0.3/0.5/0.8, geometric 0.5/0.7} (45 settings). Marginal means: survival 0.3 /
    0.5 / 0.7 -> 175 / 189 / 238 mm; geometric 0.7 161, set 0.3 183, set 0.5 187, geometric 0.5 196, set
    0.8 268 mm; sigma x0.5 / x1 / x1.5 -> 192 / 193 / 216 mm. Chosen: the PF's sigma, survival 0.3,
    geometric shrink 0.7: 148 mm (seeds 0-2), 162 mm on held-out seeds 3-7 (PF there: 148 mm; the seed
    spread, +-25 mm, is larger than the gaps between the best settings).
    """

    def __init__(self, scorer, n_particles=30, layers: int = 5, sigma: np.ndarray | None = None,
                 survival: float = 0.3, diffusion: str = "geometric", shrink: float = 0.7,
                 sigma_min: np.ndarray | None = None, estimate: str = "mean", scheme: str = "systematic",
                 seed: int = 0, motion: str = "rw", velocity_gain: float = 1.0, velocity_dofs: str = "all"):
        super().__init__(scorer, seed)
        _set_motion(self, motion, velocity_gain, velocity_dofs)
        if estimate not in ("mean", "best"):
            raise ValueError(f"estimate: expected 'mean' or 'best', got {estimate!r}")
        if diffusion not in ("set", "geometric"):
            raise ValueError(f"diffusion: expected 'set' or 'geometric', got {diffusion!r}")
        if not 0.0 < survival < 1.0:
            raise ValueError(f"survival: expected a rate in (0, 1), got {survival}")
        sizes = np.broadcast_to(np.asarray(n_particles, dtype=np.int64), (layers,)).copy()
        if layers < 1 or (sizes < 2).any():
            raise ValueError(f"n_particles: expected at least 2 particles in each of >= 1 layers, got {n_particles}")
        self.sizes, self.layers = sizes, layers
        self.sigma = default_sigma(40.0, 0.05, 0.08) if sigma is None else np.asarray(sigma, dtype=np.float64)
        self.sigma_min = 0.1 * self.sigma if sigma_min is None else np.asarray(sigma_min, dtype=np.float64)
        self.survival, self.diffusion, self.shrink, self.estimate = survival, diffusion, shrink, estimate
        self.resample = resampling.SCHEMES[scheme]

    @property
    def evaluations_per_frame(self) -> int:
        return int(self.sizes.sum())

    def init(self, y0) -> None:
        super().init(y0)
        self.particles_ = np.repeat(self.y_[None], self.sizes[-1], axis=0)
        self.weights_ = np.full(self.sizes[-1], 1.0 / self.sizes[-1])

    def _coast(self) -> np.ndarray:
        """No observation: predict only (the last layer's particles diffuse with the dynamics noise)."""
        self.particles_ = self._diffuse(self.particles_, self.sigma)
        return _weighted_mean(self.particles_, self.weights_)

    def _update(self) -> np.ndarray:
        P, W = self.particles_, self.weights_
        beta, betas, ess = 0.0, [], []
        for m in range(self.layers):
            if m == 0:
                sd = self.sigma
            elif self.diffusion == "geometric":
                sd = self.sigma * self.shrink ** m
            else:
                sd = np.maximum(self.shrink * _weighted_std(P, W), self.sigma_min)
            P = P[self.resample(W, self.rng_, int(self.sizes[m]))]
            drift = self._drift() if m == 0 else 0.0  # the motion model moves the first layer only
            P = layout.clip_to_limits(P + drift + self.rng_.normal(size=P.shape) * sd)
            F = self._score(P)
            beta = annealing_beta(F, self.survival, beta_min=beta)
            W = resampling.normalise_log_weights(beta * F)
            betas.append(beta)
            ess.append(resampling.effective_sample_size(W))
        y = P[int(np.argmax(F))].copy() if self.estimate == "best" else _weighted_mean(P, W)
        self.particles_, self.weights_, self.y_ = P, W, y
        self.history_.append({"F": float(F.max()), "betas": betas, "ess": ess, "evaluations": self.evaluations})
        return y.copy()


def weighted_gaussian(P, W, floor=None, yaw_ref: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean (d,) and covariance (d, d) of samples ``P`` (n, d) with normalised weights ``W`` (n,).

    ``Σ = Σ_i W_i (p_i − μ)(p_i − μ)ᵀ + diag(floor²)``: the floor (d,) (same units as P) keeps Σ
    positive definite when few samples carry the weight. With ``yaw_ref`` (radians) column
    :data:`layout.YAW` is treated as an angle: deviations are taken wrapped around ``yaw_ref`` and the
    mean yaw is wrapped to [-π, π).
    """
    P = np.asarray(P, dtype=np.float64)
    W = np.asarray(W, dtype=np.float64)
    if P.ndim != 2 or W.shape != (len(P),):
        raise ValueError(f"weighted_gaussian: expected P (n, d) and W (n,), got {P.shape} and {W.shape}")
    if yaw_ref is not None:
        P = P.copy()
        P[:, layout.YAW] = yaw_ref + layout.wrap_angle(P[:, layout.YAW] - yaw_ref)
    mu = W @ P
    D = P - mu
    cov = (D * W[:, None]).T @ D
    if floor is not None:
        cov[np.diag_indices_from(cov)] += np.broadcast_to(np.asarray(floor, dtype=np.float64) ** 2, len(mu))
    if yaw_ref is not None:
        mu[layout.YAW] = layout.wrap_angle(mu[layout.YAW])
    return mu, cov


class GaussianParticleFilter(_Tracker):
    """Gaussian particle filter (Kotecha & Djurić 2003) in the full 40-d space.

    The posterior is one Gaussian ``N(μ, Σ)``. Each frame: predict ``Σ ← Σ + diag(sigma^2)`` (random-walk
    dynamics, μ unchanged); draw ``n_particles`` samples from it, clip them to the joint limits (yaw
    wrapped); weight by ``exp(F / temperature)``; set μ, Σ to the weighted mean and covariance
    (:func:`weighted_gaussian`, plus ``diag(floor^2)``); no resampling. The estimate is μ.
    ``covariance='diag'`` keeps only the diagonal of Σ. Evaluations per frame = ``n_particles``.

    Defaults measured like :class:`AnnealedParticleFilter`'s (walk-loop, 50 frames, 30 fps, budget 149):
    a sweep of sigma in {0.5, 1, 1.5} x the PF's, temperature T in {0.25, 0.5, 1, 2, 4} (F units, F in
    [-100, 0]) and floor in {0.1, 0.25, 0.5} x sigma, plus diagonal covariance (51 settings, seeds 0-2).
    Marginal means: sigma x0.5 / x1 / x1.5 -> 182 / 149 / 153 mm; T 0.25..4 -> 174 / 165 / 155 / 151 /
    166 mm; floor 0.1 / 0.25 / 0.5 -> 170 / 162 / 153 mm; full 161 vs diag 164 mm. Chosen: the PF's sigma
    and T = 2 (as the PF), floor 0.25 x sigma, full covariance: 143 mm (seeds 0-2), 150 mm on held-out
    seeds 3-7 (PF 148 mm); the best settings differ by less than the seed spread (+-25 mm).
    """

    def __init__(self, scorer, n_particles: int = 150, sigma: np.ndarray | None = None, temperature: float = 2.0,
                 floor: np.ndarray | None = None, covariance: str = "full", seed: int = 0, motion: str = "rw",
                 velocity_gain: float = 1.0, velocity_dofs: str = "all"):
        super().__init__(scorer, seed)
        _set_motion(self, motion, velocity_gain, velocity_dofs)
        if covariance not in ("full", "diag"):
            raise ValueError(f"covariance: expected 'full' or 'diag', got {covariance!r}")
        if n_particles < 2 or temperature <= 0:
            raise ValueError(f"n_particles >= 2 and temperature > 0 expected, got {n_particles}, {temperature}")
        self.n_particles, self.temperature, self.covariance = int(n_particles), float(temperature), covariance
        self.sigma = default_sigma(40.0, 0.05, 0.08) if sigma is None else np.asarray(sigma, dtype=np.float64)
        self.floor = 0.25 * self.sigma if floor is None else np.asarray(floor, dtype=np.float64)

    @property
    def evaluations_per_frame(self) -> int:
        return self.n_particles

    def init(self, y0) -> None:
        super().init(y0)
        self.mu_ = self.y_.copy()
        self.cov_ = np.diag(self.floor ** 2)

    def _coast(self) -> np.ndarray:
        """No observation: predict only (the covariance grows by the dynamics noise, the mean moves by the
        motion model's drift)."""
        self.mu_ = self.mu_ + self._drift()
        self.mu_[layout.YAW] = layout.wrap_angle(self.mu_[layout.YAW])
        self.cov_ = self.cov_ + np.diag(self.sigma ** 2)
        return self.mu_.copy()

    def _update(self) -> np.ndarray:
        cov = self.cov_ + np.diag(self.sigma ** 2)
        L = np.linalg.cholesky(cov)
        mu = self.mu_ + self._drift()
        P = mu + self.rng_.normal(size=(self.n_particles, layout.STATE_DIM)) @ L.T
        P = layout.clip_to_limits(P)
        F = self._score(P)
        W = resampling.normalise_log_weights(F / self.temperature)
        mu, cov = weighted_gaussian(P, W, self.floor, yaw_ref=float(mu[layout.YAW]))
        if self.covariance == "diag":
            cov = np.diag(np.diag(cov))
        self.mu_, self.cov_, self.y_ = mu, cov, mu.copy()
        self.history_.append({"F": float(F.max()), "ess": resampling.effective_sample_size(W),
                              "evaluations": self.evaluations})
        return mu.copy()



# --- the registry: every tracker a command line can name ------------------------------------------------
@dataclass(frozen=True)
class TrackerKind:
    """A tracker by name: its class, the constructor options the name implies, one line of help."""

    name: str
    cls: type
    help: str
    options: dict = field(default_factory=dict)


# constant velocity of the root (place and heading) at gain 0.5: measured on walk-1 and walk-3 (PF, seed 0)
# against 1.0 of every DOF (278 / - mm: joint velocities of noisy estimates overshoot), 0.3 of every DOF
# (120 / 92), 1.0 of the root (120 / 113) and 0.5 of the root (129 / 90); the random walk 115 / -
CONSTANT_VELOCITY = {"motion": "cv", "velocity_dofs": "root", "velocity_gain": 0.5}
_CV_HELP = ", constant velocity of the root (gain 0.5) instead of the random walk"
TRACKERS: dict[str, TrackerKind] = {k.name: k for k in (
    TrackerKind("gidrmbo", GIDRMBOTracker, "GIDRMBO, the paper's method (needs a GIDRM or activity model)"),
    TrackerKind("pf", ParticleFilter, "bootstrap particle filter, Gaussian random walk"),
    TrackerKind("apf", AnnealedParticleFilter, "annealed particle filter (5 layers), Gaussian random walk"),
    TrackerKind("gpf", GaussianParticleFilter, "Gaussian particle filter, Gaussian random walk"),
    TrackerKind("pf-cv", ParticleFilter, "bootstrap particle filter" + _CV_HELP, CONSTANT_VELOCITY),
    TrackerKind("apf-cv", AnnealedParticleFilter, "annealed particle filter" + _CV_HELP, CONSTANT_VELOCITY),
    TrackerKind("gpf-cv", GaussianParticleFilter, "Gaussian particle filter" + _CV_HELP, CONSTANT_VELOCITY),
)}
TRACKER_NAMES = tuple(TRACKERS)  # the CLI's choices (estimate --tracker, experiment errors --trackers)
DEFAULT_BUDGET = 150  # objective evaluations per frame of a baseline when none is given


def make_tracker(name: str, scorer, model=None, budget: int | None = None, seed: int = 0,
                 fps: float | None = None, **opts):
    """The tracker :data:`TRACKERS` names. ``budget`` (objective evaluations per frame, default
    :data:`DEFAULT_BUDGET`) sizes the baselines so that they run at the same budget as GIDRMBO: pf and gpf
    draw ``budget`` particles, apf spreads exactly ``budget`` over its layers (``layers`` in ``opts``,
    default 5). GIDRMBO needs ``model`` (a GIDRM, or an :class:`estimator.activities.ActivityModel`: then
    a MultiActivityTracker); its ``opts`` are MBOParams fields and its fine-tuning
    and search options; ``fps`` is the data's frame rate."""
    kind = TRACKERS.get(name)
    if kind is None:
        raise ValueError(f"--tracker: unknown tracker {name!r}; expected one of {', '.join(TRACKER_NAMES)}")
    if budget is not None and int(budget) < 2:
        raise ValueError(f"--budget: expected at least 2 objective evaluations per frame, got {budget}")
    budget = DEFAULT_BUDGET if budget is None else int(budget)
    opts = {**kind.options, **opts}
    if kind.cls is GIDRMBOTracker:
        if model is None:
            raise ValueError("--model: the gidrmbo tracker needs a trained GIDRM model (gidrmbo train)")
        tk = {k: opts.pop(k) for k in ("h_bar", "sigma_fine", "h_root", "sigma_root", "anchor", "swap_check",
                                       "style_frames", "predict_pose")
              if k in opts}
        if hasattr(model, "make_tracker"):  # an ActivityModel: GIDRMBO on each manifold, switching by score
            return model.make_tracker(scorer, seed=seed, fps=fps, params=MBOParams(**opts), **tk)
        return GIDRMBOTracker(model, scorer, params=MBOParams(**opts), seed=seed, fps=fps, **tk)
    if kind.cls is AnnealedParticleFilter:
        layers = int(opts.pop("layers", 5))
        return AnnealedParticleFilter(scorer, n_particles=layer_sizes(budget, layers), layers=layers,
                                      seed=seed, **opts)
    return kind.cls(scorer, n_particles=budget, seed=seed, **opts)
