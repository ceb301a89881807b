"""Procedural walking and jogging: smooth periodic joint-angle curves, progression and pelvis height.

A gait cycle runs over the phase ``phi in [0, 1)``: the left heel strikes at 0, the right one at 0.5.
Each joint curve is a keyframe table (degrees over the cycle, after Winter's normal-gait data for the
walk and typical running data for the jog) turned into a truncated Fourier series (6 harmonics), so
every curve is smooth and exactly periodic. Right-side curves are the left ones shifted by half a
cycle (the layout's sign rule makes mirrored DOFs use the same angle).

Consistency with the leg geometry (``scenes.skeleton``):

- the pelvis height is set so that the lowest sole point (heel or toe site) touches the floor
  (``z = 0``); the jog adds a smooth rise during its two flight phases, where no foot is on the floor;
- the forward progression within a cycle follows the stance ankle (its velocity relative to the
  pelvis, blended across double support), and the hip-flexion amplitude is scaled so that one cycle of
  that geometric progression equals the requested stride: the stance foot does not skate;
- on a curved path the inner leg's sweep is shortened and the feet are placed on the curve (a
  small hip-abduction correction, lateral offset ``+kappa * dx**2 / 2``), so turning does not make the stance foot slide sideways much.

Units: mm, radians, seconds; speed in mm/s, cadence in gait cycles (strides) per second.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scenes import layout
from scenes.motion import Motion
from scenes.skeleton import Skeleton, forward_kinematics, get_subject, site_positions

KINDS = ("walk", "jog")
_I = layout.index
_DEG = math.pi / 180.0
_HARMONICS = 6
_GRID = 360  # phase samples used to derive progression and height


class Periodic:
    """A smooth 1-periodic function ``f(phi) = a0 + sum_k a_k cos(2 pi k phi) + b_k sin(2 pi k phi)``."""

    def __init__(self, coef: np.ndarray):
        self.coef = np.asarray(coef, dtype=np.float64)  # (K + 1, 2): [cos, sin]; coef[0, 1] unused

    @classmethod
    def fit(cls, samples: np.ndarray, harmonics: int = _HARMONICS) -> "Periodic":
        """Least-squares truncated Fourier series of values sampled at ``phi = arange(n) / n``."""
        n = len(samples)
        F = np.fft.rfft(samples) / n
        K = min(harmonics, n // 2 - 1)
        coef = np.zeros((K + 1, 2))
        coef[0, 0] = F[0].real
        coef[1:, 0] = 2 * F[1:K + 1].real
        coef[1:, 1] = -2 * F[1:K + 1].imag
        return cls(coef)

    @classmethod
    def from_keys(cls, keys, harmonics: int = _HARMONICS, scale: float = 1.0) -> "Periodic":
        """From keyframes ``[(phi, value), ...]`` with phi in [0, 1): periodic Catmull-Rom (cubic Hermite)
        interpolation on a dense grid, then the truncated Fourier series."""
        k = np.asarray(sorted(keys), dtype=np.float64)
        n = len(k)
        x = np.concatenate([k[-2:, 0] - 1.0, k[:, 0], k[:2, 0] + 1.0])  # two wrapped keys each side
        y = np.concatenate([k[-2:, 1], k[:, 1], k[:2, 1]]) * scale
        m = (y[2:] - y[:-2]) / (x[2:] - x[:-2])  # tangents at x[1:-1]
        phi = np.arange(_GRID) / _GRID
        q = (phi - x[2]) % 1.0 + x[2]  # into [first key, first key + 1)
        i = np.searchsorted(x, q, side="right") - 1  # segment [x[i], x[i+1]], 2 <= i <= n + 1
        h = x[i + 1] - x[i]
        u = (q - x[i]) / h
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        vals = h00 * y[i] + h10 * h * m[i - 1] + h01 * y[i + 1] + h11 * h * m[i]
        assert n >= 2
        return cls.fit(vals, harmonics)

    def __call__(self, phi) -> np.ndarray:
        phi = np.asarray(phi, dtype=np.float64)
        k = np.arange(len(self.coef))
        ang = 2 * np.pi * phi[..., None] * k
        return np.cos(ang) @ self.coef[:, 0] + np.sin(ang) @ self.coef[:, 1]

    @property
    def mean(self) -> float:
        return float(self.coef[0, 0])

    def shifted(self, d: float) -> "Periodic":
        """``g(phi) = f(phi - d)``."""
        k = np.arange(len(self.coef))
        c, s = np.cos(2 * np.pi * k * d), np.sin(2 * np.pi * k * d)
        a, b = self.coef[:, 0], self.coef[:, 1]
        return Periodic(np.stack([a * c - b * s, a * s + b * c], axis=1))

    def scaled(self, amplitude: float, offset: float = 0.0) -> "Periodic":
        """``mean + offset + amplitude * (f - mean)``."""
        coef = self.coef * amplitude
        coef[0, 0] = self.coef[0, 0] + offset
        return Periodic(coef)


# --- keyframe tables: (phase, degrees) for the LEFT side, left heel strike at phase 0 -------------
_TABLES = {
    "walk": {
        "duty": 0.62,  # fraction of the cycle a foot is on the floor
        "hip": [(0.0, 28), (0.10, 24), (0.30, 6), (0.50, -10), (0.60, -4), (0.75, 22), (0.87, 31)],
        "knee": [(0.0, 4), (0.13, 17), (0.38, 5), (0.50, 24), (0.62, 55), (0.72, 63), (0.85, 30), (0.96, 5)],
        "ankle": [(0.0, 0), (0.07, -6), (0.30, 6), (0.48, 10), (0.62, -17), (0.72, -6), (0.85, 2)],
        "hip_abd": [(0.0, 1), (0.20, -2), (0.50, 1), (0.70, 4), (0.90, 2)],
        "hip_rot": [(0.0, 2), (0.30, -2), (0.60, -3), (0.85, 3)],
        "pelvis_yaw": 4.0, "pelvis_roll": 3.5, "thorax_twist": 3.0, "pitch": 2.0, "torso_flex": 2.0,
        "shoulder_mean": 4.0, "shoulder_amp": 15.0, "shoulder_abd": 9.0, "shoulder_rot": 5.0,
        "elbow_mean": 24.0, "elbow_amp": 9.0, "flight": 0.0,
        "stride_per_leg": 1.45, "ref_speed": 1300.0,
    },
    "jog": {
        "duty": 0.35,
        "hip": [(0.0, 35), (0.18, 10), (0.35, -18), (0.45, -12), (0.62, 20), (0.80, 45), (0.92, 40)],
        "knee": [(0.0, 15), (0.13, 38), (0.35, 15), (0.50, 55), (0.68, 100), (0.82, 88), (0.91, 50), (0.97, 24)],
        "ankle": [(0.0, 5), (0.12, 18), (0.35, -25), (0.45, -15), (0.65, 0), (0.85, 8)],
        "hip_abd": [(0.0, 0), (0.20, -3), (0.50, 1), (0.70, 4), (0.90, 2)],
        "hip_rot": [(0.0, 2), (0.30, -3), (0.60, -3), (0.85, 3)],
        "pelvis_yaw": 6.0, "pelvis_roll": 4.0, "thorax_twist": 6.0, "pitch": 6.0, "torso_flex": 4.0,
        "shoulder_mean": -6.0, "shoulder_amp": 24.0, "shoulder_abd": 12.0, "shoulder_rot": 18.0,
        "elbow_mean": 88.0, "elbow_amp": 12.0, "flight": 60.0,
        "stride_per_leg": 2.2, "ref_speed": 3000.0,
    },
}
DEFAULT_SPEED = {"walk": 1300.0, "jog": 3000.0}


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _in_window(phi, start, length):
    """Position (0..1) of phi inside the periodic window [start, start + length), NaN outside."""
    u = ((phi - start) % 1.0) / length
    return np.where(u < 1.0, u, np.nan)


@dataclass
class GaitCycle:
    """One gait cycle of a subject: joint curves plus the consistent progression and pelvis height.

    ``pose(phi)`` gives (n, 40) poses for phases ``phi`` (any real numbers; period 1) with the root
    at x = progression, y = 0, heading +x; ``motion_along(path, ...)`` lays the gait on a path.
    """

    kind: str
    subject: str
    stride: float  # mm travelled per cycle
    cadence: float  # cycles per second
    arm_swing: float
    curves: dict = field(repr=False)  # DOF index -> Periodic (radians)
    progress: Periodic = field(repr=False)  # S(phi) - phi, so that progression = stride * (phi + S)
    height: Periodic = field(repr=False)  # pelvis z, mm
    sway: Periodic = field(repr=False)  # pelvis lateral offset (+ = left of the path), mm
    foot_x: dict = field(repr=False)  # "l"/"r" -> Periodic: ankle x relative to the pelvis, mm
    stance: dict = field(repr=False)  # "l"/"r" -> (start phase, duty)

    @property
    def speed(self) -> float:
        """Mean forward speed, mm/s."""
        return self.stride * self.cadence

    @property
    def period(self) -> float:
        """Seconds per cycle."""
        return 1.0 / self.cadence

    def progression(self, phi) -> np.ndarray:
        """Forward distance (mm) at phases phi; progression(phi + 1) = progression(phi) + stride."""
        phi = np.asarray(phi, dtype=np.float64)
        return self.stride * (phi + self.progress(phi))

    def joint_angles(self, phi) -> np.ndarray:
        """(n, 40) poses with the root at the origin (z = pelvis height), heading 0, at phases phi."""
        phi = np.atleast_1d(np.asarray(phi, dtype=np.float64))
        out = np.zeros((len(phi), layout.STATE_DIM))
        for idx, f in self.curves.items():
            out[:, idx] = f(phi)
        out[:, 2] = self.height(phi)
        return out

    def pose(self, phi) -> np.ndarray:
        """(n, 40) poses walking along +x from the origin at phases phi."""
        out = self.joint_angles(phi)
        out[:, 0] = self.progression(np.atleast_1d(phi))
        out[:, 1] = self.sway(np.atleast_1d(phi))
        return out

    def motion_along(self, path, frames: int, fps: float, phase0: float = 0.0, s0: float = 0.0,
                     source: str = "gait", meta: dict | None = None) -> Motion:
        """The gait laid on ``path`` (see :class:`EllipsePath`): frame k has phase
        ``phase0 + cadence * k / fps``; the pelvis moves along the path by the progression, with its
        heading along the path's tangent. Curvature corrections keep the stance foot in place."""
        k = np.arange(int(frames))
        phi = phase0 + self.cadence * k / fps
        s = s0 + self.progression(phi) - self.progression(np.array([phase0]))[0]
        x, y, psi, kappa = path.at(s)
        Y = self.joint_angles(phi)
        # turning: inner leg sweeps less, feet land on the curve (lateral offset +kappa * dx^2 / 2)
        skel = Skeleton.from_subject(self.subject)
        leg = skel.subject.thigh + skel.subject.shank
        w = skel.subject.hip_width
        for side, sign in (("l", 1.0), ("r", -1.0)):
            hip = _I(f"{side}_hip.flexion")
            mean = self.curves[hip].mean
            Y[:, hip] = mean + (Y[:, hip] - mean) * (1.0 - sign * kappa * w)
            dx = self.foot_x[side](phi)
            dy = kappa * dx * dx / 2.0
            Y[:, _I(f"{side}_hip.abduction")] += sign * dy / leg
        lat = self.sway(phi)
        Y[:, 0] = x - np.sin(psi) * lat
        Y[:, 1] = y + np.cos(psi) * lat
        Y[:, layout.YAW] = layout.wrap_angle(psi + Y[:, layout.YAW])
        info = {"kind": self.kind, "stride_mm": self.stride, "cadence_hz": self.cadence,
                "speed_mm_s": self.speed, "arm_swing": self.arm_swing, "phase0": phase0}
        info.update(meta or {})
        return Motion(Y, fps, self.subject, source, info)


def default_stride(kind: str, speed: float, subject: str = "S1") -> float:
    """A natural stride (mm per cycle) for a speed (mm/s): ~1.45 leg lengths at 1.3 m/s walking,
    ~2.2 at 3 m/s jogging, growing with the square root of speed."""
    t = _table(kind)
    s = get_subject(subject)
    leg = s.thigh + s.shank + s.ankle_height
    return t["stride_per_leg"] * leg * math.sqrt(max(speed, 1.0) / t["ref_speed"])


def _table(kind: str) -> dict:
    if kind not in _TABLES:
        raise ValueError(f"gait: field 'kind' must be one of {', '.join(KINDS)}, got {kind!r}")
    return _TABLES[kind]


def _resolve(kind, speed, stride, cadence, subject):
    given = sum(v is not None for v in (speed, stride, cadence))
    for name, v in (("speed", speed), ("stride", stride), ("cadence", cadence)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"gait: field '{name}' must be a positive number, got {v!r}")
    if given == 3:
        if abs(speed - stride * cadence) > 1e-6 * speed:
            raise ValueError("gait: fields 'speed', 'stride', 'cadence' are inconsistent "
                             "(need speed = stride * cadence); give at most two")
        return speed, stride, cadence
    if stride is not None and cadence is not None:
        return stride * cadence, stride, cadence
    if speed is None:
        if stride is not None:
            speed = DEFAULT_SPEED[kind] * (stride / default_stride(kind, DEFAULT_SPEED[kind], subject)) ** 2
        elif cadence is not None:
            speed = DEFAULT_SPEED[kind]
            stride = speed / cadence
            return speed, stride, cadence
        else:
            speed = DEFAULT_SPEED[kind]
    if stride is None and cadence is None:
        stride = default_stride(kind, speed, subject)
    elif stride is None:
        stride = speed / cadence
    return speed, stride, speed / stride


def gait_cycle(kind: str = "walk", speed: float | None = None, stride: float | None = None,
               cadence: float | None = None, arm_swing: float = 1.0, subject: str = "S1",
               knee_scale: float = 1.0, lean: float = 0.0) -> GaitCycle:
    """Build a walk or jog cycle for ``subject``.

    Give any two of ``speed`` (mm/s), ``stride`` (mm per cycle) and ``cadence`` (cycles/s), or one
    (the other follows from :func:`default_stride`), or none (1.3 m/s walk, 3 m/s jog).
    ``arm_swing`` scales the shoulder swing (1 = natural, 0 = none); ``knee_scale`` the swing-knee
    flexion; ``lean`` (radians) adds forward trunk lean.
    """
    t = _table(kind)
    speed, stride, cadence = _resolve(kind, speed, stride, cadence, subject)
    if not (np.isfinite(arm_swing) and 0 <= arm_swing <= 3):
        raise ValueError(f"gait: field 'arm_swing' must be in [0, 3], got {arm_swing!r}")
    skel = Skeleton.from_subject(subject)
    sp = speed / t["ref_speed"]
    D = _DEG
    curves: dict[int, Periodic] = {}
    pitch = Periodic(np.array([[t["pitch"] * D + lean, 0.0], [0.0, 0.0], [0.3 * D, 0.0]]))  # 2x cadence wobble
    roll = Periodic.from_keys([(0.0, 0.0), (0.15, t["pelvis_roll"]), (0.40, 0.0),
                               (0.65, -t["pelvis_roll"]), (0.90, 0.0)], scale=D)
    yaw = Periodic(np.array([[0.0, 0.0], [-t["pelvis_yaw"] * D, 0.0]]))  # left hip forward at phi = 0
    curves[layout.YAW] = yaw
    curves[_I("root_rot.pitch")] = pitch
    curves[_I("root_rot.roll")] = roll
    curves[_I("torso.flexion")] = Periodic(np.array([[t["torso_flex"] * D, 0.0]]))
    curves[_I("torso.lateral")] = roll.scaled(0.85)  # keep the thorax upright
    curves[_I("torso.twist")] = yaw.scaled(-(t["pelvis_yaw"] + t["thorax_twist"]) / t["pelvis_yaw"])
    curves[_I("head.flexion")] = Periodic(np.array([[-0.7 * (t["pitch"] + t["torso_flex"]) * D - 0.7 * lean, 0.0]]))
    curves[_I("head.twist")] = yaw.scaled(0.5 * t["thorax_twist"] / t["pelvis_yaw"])

    knee = Periodic.from_keys(t["knee"], scale=D)
    knee = knee.scaled(knee_scale)
    kmin = float(np.min(knee(np.arange(_GRID) / _GRID)))
    if kmin < 0.5 * D:  # stay inside the knee's limit [0, 150 deg] without clipping
        knee = knee.scaled(1.0, 0.5 * D - kmin)
    ankle = Periodic.from_keys(t["ankle"], scale=D)
    hip_abd = Periodic.from_keys(t["hip_abd"], scale=D)
    hip_rot = Periodic.from_keys(t["hip_rot"], scale=D)
    hip0 = Periodic.from_keys(t["hip"], scale=D)
    swing = t["shoulder_amp"] * D * arm_swing * min(1.6, math.sqrt(sp))
    for side, d, sign in (("l", 0.0, 1.0), ("r", 0.5, -1.0)):
        curves[_I(f"{side}_knee.flexion")] = knee.shifted(d)
        curves[_I(f"{side}_ankle.flexion")] = ankle.shifted(d)
        # frontal plane: compensate the pelvis roll so the legs stay near vertical
        curves[_I(f"{side}_hip.abduction")] = Periodic(hip_abd.shifted(d).coef - sign * roll.coef)
        curves[_I(f"{side}_hip.rotation")] = hip_rot.shifted(d)
        # arms counter-swing: the left arm is forward when the right leg is (phase ~0.55)
        peak = 0.55 + d
        curves[_I(f"{side}_shoulder.flexion")] = Periodic(np.array(
            [[t["shoulder_mean"] * D, 0.0], [swing * math.cos(2 * math.pi * peak), swing * math.sin(2 * math.pi * peak)]]))
        el = t["elbow_amp"] * D * (0.5 + 0.5 * arm_swing)
        pe = peak + 0.05
        curves[_I(f"{side}_elbow.flexion")] = Periodic(np.array(
            [[t["elbow_mean"] * D, 0.0], [el * math.cos(2 * math.pi * pe), el * math.sin(2 * math.pi * pe)]]))
        curves[_I(f"{side}_shoulder.abduction")] = Periodic(np.array([[t["shoulder_abd"] * D, 0.0]]))
        curves[_I(f"{side}_shoulder.rotation")] = Periodic(np.array([[t["shoulder_rot"] * D, 0.0]]))
        curves[_I(f"{side}_wrist.flexion")] = Periodic(np.array([[6.0 * D, 0.0]]))

    phi = np.arange(_GRID) / _GRID
    duty = t["duty"]
    stance = {"l": (0.0, duty), "r": (0.5, duty)}

    def grid_fk(c: dict):
        Y = np.zeros((_GRID, layout.STATE_DIM))
        for idx, f in c.items():
            Y[:, idx] = f(phi)
        return forward_kinematics(Y, skel)

    # hip flexion is relative to the pelvis: subtract its forward pitch. Then plant the stance foot:
    # solve the left hip flexion during stance (IK, Newton) so that the ankle moves backwards
    # linearly, sweeping stride * duty; blend smoothly into the table's swing; right = left + 1/2.
    hip_l = hip0.scaled(1.0, -pitch.mean)
    il, ir = _I("l_hip.flexion"), _I("r_hip.flexion")
    ank = _JOINT["l_ankle"]
    c = dict(curves)
    c[il], c[ir] = hip_l, hip_l.shifted(0.5)
    h = hip_l(phi)
    _, pg = grid_fk(c)
    st = phi < duty
    x0, x1 = pg[0, ank, 0], pg[int(duty * _GRID), ank, 0]
    centre, sweep = (x0 + x1) / 2, stride * duty
    target = centre + sweep / 2 - sweep * phi / duty
    hs = h.copy()
    for _ in range(5):
        c[il] = Periodic.fit(np.where(st, hs, h), harmonics=_GRID // 2 - 2)
        _, pg = grid_fk(c)
        c[il] = Periodic.fit(np.where(st, hs + 1e-4, h), harmonics=_GRID // 2 - 2)
        _, pg2 = grid_fk(c)
        dxdh = (pg2[:, ank, 0] - pg[:, ank, 0]) / 1e-4
        err = pg[:, ank, 0] - target
        hs = np.where(st, hs - err / np.where(np.abs(dxdh) > 1.0, dxdh, 1.0), hs)
    corr = np.where(st, hs - h, 0.0)
    k_to, k_hs = int(round(duty * _GRID)) - 1, 0
    u = np.clip((phi - phi[k_to]) / (1.0 - phi[k_to]), 0.0, 1.0)
    swing = corr[k_to] + (corr[k_hs] - corr[k_to]) * _smoothstep(u)
    hip_l = Periodic.fit(h + np.where(st, corr, swing), harmonics=10)
    curves[il], curves[ir] = hip_l, hip_l.shifted(0.5)

    def geometry():
        c = curves
        Rg, pg = grid_fk(c)
        sole = {sd: np.minimum(site_positions(Rg, pg, skel, f"{sd}_heel")[:, 2],
                               site_positions(Rg, pg, skel, f"{sd}_toe")[:, 2]) for sd in "lr"}
        ax = {sd: pg[:, _JOINT[f"{sd}_ankle"], :2] for sd in "lr"}
        # per-phase velocity of the pelvis (mm per unit phase; forward, lateral) from the anchoring foot
        dphi = 1.0 / _GRID
        vel = {sd: -(np.roll(ax[sd], -1, axis=0) - np.roll(ax[sd], 1, axis=0)) / (2 * dphi) for sd in "lr"}
        wl = np.zeros(_GRID)
        ds = max(duty - 0.5, 0.0)
        if ds > 0:  # double support: hand over smoothly from the trailing to the leading foot
            u0 = _in_window(phi, 0.0, ds)
            u1 = _in_window(phi, 0.5, ds)
            wl = np.where(~np.isnan(u0), _smoothstep(np.nan_to_num(u0)), 0.0)
            single_l = ~np.isnan(_in_window(phi, ds, 0.5 - ds))
            wl = np.where(single_l, 1.0, wl)
            wl = np.where(~np.isnan(u1), 1.0 - _smoothstep(np.nan_to_num(u1)), wl)
            v = wl[:, None] * vel["l"] + (1 - wl[:, None]) * vel["r"]
        else:  # flight: interpolate the velocity linearly between the stances
            inl = ~np.isnan(_in_window(phi, 0.0, duty))
            inr = ~np.isnan(_in_window(phi, 0.5, duty))
            v = np.where(inl[:, None], vel["l"], np.where(inr[:, None], vel["r"], np.nan))
            # flight: ballistic, the forward speed of mid-stance; lateral speed interpolated
            idx = np.arange(_GRID)
            ok = ~np.isnan(v[:, 0])
            mid = ~np.isnan(_in_window(phi, 0.25 * duty, 0.5 * duty)) | ~np.isnan(_in_window(phi, 0.5 + 0.25 * duty,
                                                                                             0.5 * duty))
            vx = np.where(ok, v[:, 0], np.median(v[mid, 0]))
            v = np.stack([vx, np.interp(idx, idx[ok], v[ok, 1], period=_GRID)], axis=1)
        return c, sole, ax, v

    c, sole, ax, v = geometry()
    lat = np.cumsum(v[:, 1]) / _GRID  # lateral sway of the pelvis that keeps the stance foot in place
    lat -= np.linspace(0.0, lat[-1], _GRID)  # (left/right symmetry makes the drift ~0; remove rounding)
    sway = Periodic.fit(lat - lat.mean(), harmonics=8)
    v = v[:, 0]
    vnorm = v / np.mean(v)  # progression rate relative to the mean (1 on average)
    S = np.cumsum(vnorm) / _GRID
    S = S - vnorm / (2 * _GRID)  # trapezoid-centred cumulative sum
    delta = S - phi
    delta -= delta[0]
    progress = Periodic.fit(delta, harmonics=8)
    lowest = np.minimum(sole["l"], sole["r"])
    z = -lowest
    if t["flight"] > 0:
        # rise from push-off through the flight to just after touch-down
        lead, lag = 0.06, 0.04
        for start in (duty - lead, 0.5 + duty - lead):
            u = _in_window(phi, start, 0.5 - duty + lead + lag)
            z = z + np.where(np.isnan(u), 0.0, t["flight"] * np.sin(np.pi * np.nan_to_num(u)) ** 2)
    height = Periodic.fit(z, harmonics=8)
    foot_x = {sd: Periodic.fit(ax[sd][:, 0], harmonics=8) for sd in "lr"}
    return GaitCycle(kind, skel.subject.name, stride, cadence, arm_swing, curves, progress, height, sway, foot_x,
                     stance)


from scenes.skeleton import JOINTS as _JOINTS  # noqa: E402

_JOINT = {n: i for i, n in enumerate(_JOINTS)}


class EllipsePath:
    """A closed ellipse on the floor, travelled counter-clockwise, parameterised by arc length (mm)."""

    def __init__(self, a: float = 1600.0, b: float = 1100.0, center=(0.0, 0.0), samples: int = 8192):
        if not (a > 0 and b > 0):
            raise ValueError(f"ellipse path: semi-axes must be positive, got a={a}, b={b}")
        self.a, self.b, self.center = float(a), float(b), (float(center[0]), float(center[1]))
        th = np.linspace(0.0, 2 * np.pi, samples + 1)
        seg = np.hypot(np.diff(a * np.cos(th)), np.diff(b * np.sin(th)))
        self._theta = th
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self._s[-1])

    def at(self, s):
        """Position x, y (mm), tangent heading psi (rad, unwrapped, +2 pi per lap) and signed
        curvature kappa (1/mm, > 0 turning left) at arc lengths s (any real numbers)."""
        s = np.asarray(s, dtype=np.float64)
        lap = np.floor(s / self.length)
        th = np.interp(s - lap * self.length, self._s, self._theta)
        a, b = self.a, self.b
        x = self.center[0] + a * np.cos(th)
        y = self.center[1] + b * np.sin(th)
        tangent = np.arctan2(b * np.cos(th), -a * np.sin(th))
        psi = th + np.pi / 2 + layout.wrap_angle(tangent - th - np.pi / 2) + 2 * np.pi * lap
        kappa = a * b / (a * a * np.sin(th) ** 2 + b * b * np.cos(th) ** 2) ** 1.5
        return x, y, psi, kappa


class LinePath:
    """A straight line from ``start`` (mm) with heading ``heading`` (rad)."""

    def __init__(self, start=(0.0, 0.0), heading: float = 0.0):
        self.start, self.heading = (float(start[0]), float(start[1])), float(heading)
        self.length = math.inf

    def at(self, s):
        s = np.asarray(s, dtype=np.float64)
        c, n = math.cos(self.heading), math.sin(self.heading)
        return (self.start[0] + c * s, self.start[1] + n * s, np.full_like(s, self.heading), np.zeros_like(s))


def loop_motion(kind: str = "walk", subject: str = "S1", fps: float = 60.0, frames: int | None = None,
                speed: float | None = None, arm_swing: float = 1.0, path: EllipsePath | None = None,
                phase0: float = 0.0, source: str | None = None, **gait_kw) -> Motion:
    """A gait on a closed path with a whole number of cycles per lap, so that frame ``lap_frames``
    equals frame 0 (both sub-vectors closed). ``frames=None`` gives exactly one lap."""
    path = path or EllipsePath()
    _table(kind)
    speed = DEFAULT_SPEED[kind] if speed is None else speed
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"gait: field 'fps' must be a positive number, got {fps!r}")
    stride0 = gait_kw.pop("stride", None) or default_stride(kind, speed, subject)
    n_cycles = max(1, round(path.length / stride0))
    stride = path.length / n_cycles
    lap_frames = max(2, round(n_cycles * stride / speed * fps))
    cadence = n_cycles * fps / lap_frames  # exact: lap_frames frames = n_cycles cycles
    cyc = gait_cycle(kind, stride=stride, cadence=cadence, arm_swing=arm_swing, subject=subject, **gait_kw)
    n = lap_frames if frames is None else int(frames)
    if n < 1:
        raise ValueError(f"gait: field 'frames' must be a positive integer, got {frames!r}")
    return cyc.motion_along(path, n, fps, phase0=phase0, source=source or f"{kind}-loop",
                            meta={"lap_frames": lap_frames, "cycles_per_lap": n_cycles,
                                  "path": {"type": "ellipse", "a_mm": path.a, "b_mm": path.b,
                                           "center_mm": list(path.center), "length_mm": path.length}})
