"""Plausibility of a motion as a human gait (``gidrmbo motion info``): speed, gait period, root
height, knee flexion, stance foot sliding. Pure numpy; no thresholds applied."""
from __future__ import annotations

import numpy as np

from scenes import layout
from scenes.motion import Motion
from scenes.skeleton import Skeleton, forward_kinematics, site_positions


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """``sum_t x[t] x[t + lag]`` for lags 0..T-1 of a 1-d signal (``np.correlate(x, x, "full")[T-1:]``),
    by FFT: O(T log T), so a long take (100,000 frames) takes milliseconds, not minutes."""
    T = len(x)
    n = 1 << int(2 * T - 1).bit_length()
    f = np.fft.rfft(x, n)
    return np.fft.irfft(f * np.conj(f), n)[:T]


def gait_stats(motion: Motion, subject=None) -> dict:
    """Facts a human gait must satisfy: speed (m/s), gait period (s), root height range (mm), knee
    flexion range (degrees), stance foot sliding speed (m/s). Pure numpy; no thresholds applied."""
    Y = motion.poses
    skel = Skeleton.from_subject(subject or (motion.subject if motion.subject in ("S1", "S2", "S3") else "S1"))
    T, fps = len(Y), motion.fps
    out: dict = {"frames": T, "fps": fps, "duration_s": motion.duration}
    xy = Y[:, 0:2]
    if T > 1:
        path = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) / 1000.0
        out["path_length_m"] = path
        out["speed_mps"] = path / motion.duration
        out["net_speed_mps"] = float(np.linalg.norm(xy[-1] - xy[0])) / 1000.0 / motion.duration
    out["root_height_mm"] = (float(Y[:, 2].min()), float(Y[:, 2].max()))
    kn = np.rad2deg(Y[:, [layout.index("l_knee.flexion"), layout.index("r_knee.flexion")]])
    out["knee_flexion_deg"] = (float(kn.min()), float(kn.max()))
    # gait period: autocorrelation of the left knee angle, first peak after the first zero crossing
    out["gait_period_s"] = None
    k = kn[:, 0] - kn[:, 0].mean()
    if T >= 8 and np.any(k):
        ac = autocorrelation(k) / np.arange(T, 0, -1)
        ac = ac / ac[0]
        neg = np.nonzero(ac < 0)[0]
        if len(neg):
            lo = neg[0]
            hi = min(T - 1, int(T * 0.75), int(2.5 * fps))  # human gait periods are under 2.5 s
            if hi > lo + 1:
                seg = ac[lo:hi + 1]
                peaks = [i for i in range(1, len(seg) - 1) if seg[i] >= seg[i - 1] and seg[i] > seg[i + 1]]
                if peaks and max(seg[i] for i in peaks) > 0.3:
                    best = max(seg[i] for i in peaks)
                    pk = lo + next(i for i in peaks if seg[i] >= 0.8 * best)  # first strong peak
                    if ac[pk] > 0.3:
                        out["gait_period_s"] = pk / fps
    if out["gait_period_s"] is None and motion.meta.get("loop") == "wrap":
        out["gait_period_s"] = motion.duration + 1.0 / fps  # the clip is one cycle (last frame wraps)
        out["gait_period_note"] = "one cycle clip"
    # stance sliding: the foot (midpoint of toe tip and heel) while it is flat on the floor (toe and
    # heel both within 30 mm of the foot's lowest level, its 5th percentile); speed should be ~0
    Rg, pg = forward_kinematics(Y, skel)
    slides, stance_frac = [], []
    for s in "lr":
        toe = site_positions(Rg, pg, skel, f"{s}_toe")
        heel = site_positions(Rg, pg, skel, f"{s}_heel")
        level = np.percentile(np.minimum(toe[:, 2], heel[:, 2]), 5)
        stance = (toe[:, 2] < level + 30.0) & (heel[:, 2] < level + 30.0)
        if T > 2 and stance[1:-1].any():
            v = np.linalg.norm(np.gradient(0.5 * (toe + heel)[:, :2], axis=0), axis=1) * fps / 1000.0
            slides.append(float(np.median(v[1:-1][stance[1:-1]])))
        stance_frac.append(float(stance.mean()))
    out["stance_slide_mps"] = max(slides) if slides else None
    out["stance_fraction"] = stance_frac
    return out


def format_stats(st: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    lines = [f"frames {st['frames']}, fps {st['fps']:.6g}, duration {st['duration_s']:.3f} s"]
    if "speed_mps" in st:
        lines.append(f"speed {st['speed_mps']:.3f} m/s along the path ({st['net_speed_mps']:.3f} m/s net), "
                     f"path {st['path_length_m']:.2f} m")
    lines.append(f"gait period {f(st['gait_period_s'], '.3f')} s" + (f" ({st['gait_period_note']})" if "gait_period_note" in st else ""))
    lines.append(f"root height {st['root_height_mm'][0]:.0f}..{st['root_height_mm'][1]:.0f} mm")
    lines.append(f"knee flexion {st['knee_flexion_deg'][0]:.1f}..{st['knee_flexion_deg'][1]:.1f} deg")
    lines.append(f"stance foot sliding {f(st['stance_slide_mps'], '.3f')} m/s (median over flat-foot frames), "
                 f"flat-foot fraction L {st['stance_fraction'][0]:.2f} R {st['stance_fraction'][1]:.2f}")
    return "\n".join(lines)
