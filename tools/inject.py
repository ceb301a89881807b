"""Stress injectors: pure, seeded, composable transforms from one dataset to a new one.

    from tools.inject import inject
    inject("blackout", "data/walk", "data/walk-dark", frames="20:35")            # every camera
    inject("occluder", "data/walk", "data/walk-occ", shape="blob", place="auto", camera="C1", cover=0.25)
    inject("ambiguity", "data/walk", "data/walk-amb", min_iou=0.8)
    inject("noise", "data/walk", "data/walk-noisy", which="holes", strength=0.2, seed=3)
    inject("calibration", "data/walk", "data/walk-cal", rotation_deg=1.0, translation_mm=20.0, seed=3)

Every injector reads the input dataset and writes a new one (``tools.dataset.DatasetWriter``: atomic,
the input is never modified). The output carries two arrays besides the silhouettes:

- ``observed`` (T, C) bool: False where a camera saw nothing (blackout, a view the ambiguity injector
  dropped); such a view has an empty silhouette, ``tools.experiments.track`` passes it as None and the
  scorer leaves it out of F;
- ``changed`` (T, C, H, W) bool: the pixels whose silhouette differs from the clean rendering (the
  input's clean silhouette is ``silhouettes XOR changed``, so the masks stay exact through a chain).

``metadata.json`` lists every injection applied so far under ``injections`` (kind, options, seed, frames,
cameras and per-frame, per-camera facts such as the occluded fraction or the mirror IoU). Randomness
comes from ``numpy.random.default_rng([seed, kind, frame, camera])``: the same seed gives the same
bytes, and an injector's effect on a frame does not depend on the other frames, so injectors that act
on disjoint things commute. No injector edits a view that is not observed. ``depth`` and ``parts``
(when present) stay the body's truth; ``cameras.json`` holds the cameras the estimator reads (the
calibration injector perturbs them; the true ones are kept in ``metadata["true_cameras"]``).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from scenes import layout
from scenes.cameras import Camera, camera_from_dict, cameras_to_json

KINDS = ("blackout", "occluder", "ambiguity", "noise", "calibration")
NOISE_KINDS = ("erode", "dilate", "holes", "speckle", "shadow", "drop")
# strength of each noise kind: (lowest, highest, meaning)
NOISE_STRENGTH = {
    "erode": (0.0, 50.0, "radius of the erosion (px)"),
    "dilate": (0.0, 50.0, "radius of the dilation (px)"),
    "holes": (0.0, 0.9, "fraction of the silhouette's area cut out as random discs"),
    "speckle": (0.0, 0.5, "probability that a pixel flips"),
    "shadow": (0.0, 3.0, "length of the shadow on the ground over the body's height"),
    "drop": (0.0, 1.0, "fraction of the image rows dropped (one band, set to background)"),
}
OCCLUDER_SHAPES = ("pillar", "box", "blob")
# size of each shape (mm): pillar radius, height; box x, y, z extents; blob (ellipsoid) semi-axes
OCCLUDER_SIZES = {"pillar": (150.0, 2500.0), "box": (500.0, 500.0, 1200.0), "blob": (250.0, 250.0, 900.0)}
MAX_ROTATION_DEG = 45.0
MAX_TRANSLATION_MM = 2000.0
_KIND_INDEX = {k: i for i, k in enumerate(KINDS + NOISE_KINDS)}
GROUND_Z = 0.0  # mm, the floor the shadow falls on


# --- the in-memory dataset an injector transforms ------------------------------------------------------
@dataclass(frozen=True)
class Scene:
    """A dataset in memory. Arrays are never modified in place; injectors return a new Scene.

    ``cameras`` are those the estimator reads, ``true_cameras`` the real ones (what renders and projects).
    """

    metadata: dict
    cameras: tuple
    true_cameras: tuple
    arrays: dict = field(repr=False)

    @property
    def silhouettes(self) -> np.ndarray:
        return self.arrays["silhouettes"]

    @property
    def observed(self) -> np.ndarray:
        return self.arrays["observed"]

    @property
    def clean(self) -> np.ndarray:
        """The clean rendering's silhouettes (T, C, H, W): silhouettes XOR changed."""
        return self.arrays["silhouettes"] ^ self.arrays["changed"]

    @property
    def n_frames(self) -> int:
        return int(self.arrays["silhouettes"].shape[0])

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def with_silhouettes(self, sil: np.ndarray, observed: np.ndarray | None = None) -> "Scene":
        """A new scene with these silhouettes (and observation flags); ``changed`` recomputed."""
        obs = self.observed if observed is None else observed
        sil = sil & obs[:, :, None, None]
        arrays = dict(self.arrays, silhouettes=sil, observed=obs, changed=sil ^ self.clean)
        return replace(self, arrays=arrays)

    def recorded(self, record: dict) -> "Scene":
        meta = dict(self.metadata)
        meta["injections"] = list(meta.get("injections", [])) + [record]
        return replace(self, metadata=meta)


LAZY_ARRAYS = ("depth", "parts")  # never changed by an injector: read chunk by chunk, never held whole


def scene_from_dataset(ds) -> Scene:
    """A :class:`Scene` of a (lazily opened or loaded) tools.dataset.Dataset: the arrays an injector changes
    or reads whole in memory; depth and part labels (:data:`LAZY_ARRAYS`, 5 of the 7 bytes per pixel) left
    in the dataset, read a block of frames at a time."""
    arrays = {k: (v if k in LAZY_ARRAYS else np.asarray(v[:])) for k, v in ds.arrays.items()}
    T, C = arrays["silhouettes"].shape[:2]
    arrays.setdefault("observed", np.ones((T, C), bool))
    arrays.setdefault("changed", np.zeros_like(arrays["silhouettes"]))
    meta = dict(ds.metadata)
    true = meta.get("true_cameras")
    true_cams = tuple(camera_from_dict(c, f"{ds.path / 'metadata.json'}: true_cameras[{i}]")
                      for i, c in enumerate(true)) if true else tuple(ds.cameras)
    return Scene(meta, tuple(ds.cameras), true_cams, arrays)


# --- option checks ----------------------------------------------------------------------------------
def frame_range(frames, n: int, option: str = "--frames") -> tuple[int, int]:
    """'A:B' (or (A, B), or None: all) -> (start, stop) inside 0:n, else ValueError naming ``option``."""
    from tools.sources import parse_window

    if frames is None or isinstance(frames, str):
        return parse_window(frames, n, option)
    a, b = (int(v) for v in frames)
    if not 0 <= a < b <= n:
        raise ValueError(f"{option}: window {a}:{b} is outside the frames 0:{n}")
    return a, b


def camera_indices(cameras, scene: Scene, option: str = "--cameras") -> list[int]:
    """'all' / None -> every camera; 'C1,C3' or '0,2' (names or indices) -> their indices."""
    names = scene.camera_names
    if cameras is None or (isinstance(cameras, str) and cameras.strip().lower() == "all"):
        return list(range(len(names)))
    items = [s.strip() for s in cameras.split(",")] if isinstance(cameras, str) else list(cameras)
    out = []
    for item in items:
        if isinstance(item, str) and item in names:
            out.append(names.index(item))
            continue
        try:
            k = int(item)
        except (TypeError, ValueError):
            k = -1
        if not 0 <= k < len(names):
            raise ValueError(f"{option}: unknown camera {item!r}; expected names ({', '.join(names)}), indices "
                             f"0..{len(names) - 1} or 'all'")
        out.append(k)
    if not out or len(set(out)) != len(out):
        raise ValueError(f"{option}: expected distinct cameras, got {cameras!r}")
    return out


def _in_range(value, lo: float, hi: float, option: str, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{option}: expected a number ({what}), got {value!r}") from None
    if not (np.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{option}: expected {what} in [{lo:g}, {hi:g}], got {value!r}")
    return v


def _seed(seed) -> int:
    if isinstance(seed, bool) or int(seed) != seed or int(seed) < 0:
        raise ValueError(f"--seed: expected a non-negative integer, got {seed!r}")
    return int(seed)


def _rng(seed: int, kind: str, *where: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), _KIND_INDEX[kind], *map(int, where)])


def _cells(scene: Scene, a: int, b: int, cams: list[int]):
    """(t, c) of the observed views in frames [a, b) of cameras ``cams``."""
    obs = scene.observed
    return [(t, c) for t in range(a, b) for c in cams if obs[t, c]]


def _names(scene: Scene, cams: list[int]) -> list[str]:
    return [scene.camera_names[c] for c in cams]


# --- blackout ---------------------------------------------------------------------------------------
def blackout(scene: Scene, frames=None, cameras=None, seed: int = 0) -> Scene:
    """Cameras ``cameras`` (default all) see nothing in ``frames`` ('A:B'): no silhouette, not observed."""
    a, b = frame_range(frames, scene.n_frames)
    cams = camera_indices(cameras, scene)
    obs = scene.observed.copy()
    obs[a:b, cams] = False
    out = scene.with_silhouettes(scene.silhouettes, obs)
    return out.recorded({"kind": "blackout", "seed": _seed(seed), "frames": [a, b], "cameras": _names(scene, cams)})


# --- noise ------------------------------------------------------------------------------------------
def _disc(r: float) -> np.ndarray:
    import cv2

    k = 2 * int(round(r)) + 1
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def _erode(m, s, rng, ctx):
    import cv2

    return m if round(s) < 1 else cv2.erode(m.view(np.uint8), _disc(s)).astype(bool)


def _dilate(m, s, rng, ctx):
    import cv2

    return m if round(s) < 1 else cv2.dilate(m.view(np.uint8), _disc(s)).astype(bool)


def _holes(m, s, rng, ctx):
    """Random discs (radius 6 % of the silhouette's size) cut out until ``s`` of its area is gone."""
    import cv2

    area = int(m.sum())
    if s <= 0 or area == 0:
        return m
    r = max(1, int(round(0.06 * np.sqrt(area))))
    ys, xs = np.nonzero(m)
    out = m.view(np.uint8).copy()
    for _ in range(2000):
        if out.sum() <= (1.0 - s) * area:
            break
        i = int(rng.integers(len(ys)))
        cv2.circle(out, (int(xs[i]), int(ys[i])), r, 0, -1)
    return out.astype(bool)


def _speckle(m, s, rng, ctx):
    return m ^ (rng.random(m.shape) < s)


def _drop(m, s, rng, ctx):
    rows = int(round(s * m.shape[0]))
    if rows == 0:
        return m
    top = int(rng.integers(0, m.shape[0] - rows + 1))
    out = m.copy()
    out[top:top + rows] = False
    return out


# bones of the 15 markers (scenes.layout.MARKERS) and their radii (mm), the shadow's shape
_BONES = (("pelvis", "thorax", 150), ("thorax", "head", 110), ("thorax", "l_shoulder", 70), ("thorax", "r_shoulder", 70),
          ("l_shoulder", "l_elbow", 50), ("l_elbow", "l_wrist", 45), ("r_shoulder", "r_elbow", 50),
          ("r_elbow", "r_wrist", 45), ("pelvis", "l_hip", 110), ("pelvis", "r_hip", 110), ("l_hip", "l_knee", 75),
          ("l_knee", "l_ankle", 60), ("r_hip", "r_knee", 75), ("r_knee", "r_ankle", 60))
_BONE_INDEX = np.array([[layout.MARKERS.index(a), layout.MARKERS.index(b)] for a, b, _ in _BONES])
_BONE_RADIUS = np.array([r for *_, r in _BONES], float)


def shadow_mask(markers3d: np.ndarray, camera: Camera, length: float, azimuth: float) -> np.ndarray:
    """The body's shadow on the floor (z = 0) seen by ``camera``, (H, W) bool: every bone (a capsule
    between two of the 15 markers, mm) cast along the horizontal ``azimuth`` (radians), ``length``
    times its height (a light at elevation atan(1 / length)); attached at the feet."""
    import cv2

    out = np.zeros((camera.height, camera.width), np.uint8)
    if length <= 0:
        return out.astype(bool)
    d = np.array([np.cos(azimuth), np.sin(azimuth)])
    flat = markers3d[:, :2] + length * (markers3d[:, 2:3] - GROUND_Z) * d  # (15, 2) on the floor
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for (i, j), r in zip(_BONE_INDEX, _BONE_RADIUS):
        pts = np.concatenate([flat[i] + r * ring, flat[j] + r * ring])  # two discs: their hull is the capsule
        P = np.column_stack([pts, np.full(len(pts), GROUND_Z)])
        if (camera.to_camera(P)[:, 2] <= 1.0).any():
            continue  # behind the camera: not drawn
        uv = camera.project(P)
        hull = cv2.convexHull(np.round(uv * 16).astype(np.int32))
        cv2.fillConvexPoly(out, hull, 1, lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)


def _shadow(m, s, rng, ctx):
    return m | shadow_mask(ctx["markers3d"], ctx["camera"], s, ctx["azimuth"])


_NOISE = {"erode": _erode, "dilate": _dilate, "holes": _holes, "speckle": _speckle, "shadow": _shadow, "drop": _drop}


def noise(scene: Scene, which: str, strength: float, frames=None, cameras=None, seed: int = 0,
          azimuth_deg: float | None = None) -> Scene:
    """Segmentation errors of kind ``which`` (:data:`NOISE_KINDS`) at ``strength`` (:data:`NOISE_STRENGTH`) on the
    observed views of ``frames`` and ``cameras``. The shadow's light comes from ``azimuth_deg`` (default:
    drawn from the seed, one for the whole dataset)."""
    if which not in NOISE_KINDS:
        raise ValueError(f"--noise: expected one of {', '.join(NOISE_KINDS)}, got {which!r}")
    kind = which
    lo, hi, what = NOISE_STRENGTH[kind]
    s = _in_range(strength, lo, hi, "--strength", f"the {kind} strength, {what},")
    seed = _seed(seed)
    a, b = frame_range(frames, scene.n_frames)
    cams = camera_indices(cameras, scene)
    record = {"kind": "noise", "noise": kind, "strength": s, "meaning": what, "seed": seed, "frames": [a, b],
              "cameras": _names(scene, cams)}
    ctx = {}
    if kind == "shadow":
        az = float(_rng(seed, kind).uniform(0, 360)) if azimuth_deg is None else float(azimuth_deg)
        ctx["azimuth"] = np.deg2rad(az)
        record["azimuth_deg"] = az
    sil = scene.silhouettes.copy()
    for t, c in _cells(scene, a, b, cams):
        ctx.update(markers3d=scene.arrays["markers3d"][t], camera=scene.true_cameras[c])
        sil[t, c] = _NOISE[kind](sil[t, c], s, _rng(seed, kind, t, c), ctx)
    out = scene.with_silhouettes(sil)
    ch = out.arrays["changed"] ^ scene.arrays["changed"]
    record["changed_fraction"] = float(ch[a:b][:, cams].mean())
    return out.recorded(record)


# --- calibration ------------------------------------------------------------------------------------
def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (radians) about the unit ``axis``."""
    k = axis / np.linalg.norm(axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def perturb_camera(cam: Camera, rotation_deg: float, translation_mm: float, rng: np.random.Generator) -> tuple:
    """(camera turned by ``rotation_deg`` about a random axis through its centre and moved by
    ``translation_mm`` in a random direction, the axis and the direction drawn)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    R = _rotation(axis, np.deg2rad(rotation_deg)) @ cam.R
    centre = cam.center + translation_mm * direction
    return Camera(cam.name, cam.K, R, -R @ centre, cam.width, cam.height, cam.dist), axis, direction


def calibration(scene: Scene, rotation_deg: float = 0.0, translation_mm: float = 0.0, cameras=None,
                seed: int = 0) -> Scene:
    """The cameras the estimator reads are turned by ``rotation_deg`` and moved by ``translation_mm``
    (random axis and direction per camera from the seed); silhouettes and truth stay those of the true
    cameras (kept in ``metadata["true_cameras"]``)."""
    rot = _in_range(rotation_deg, 0.0, MAX_ROTATION_DEG, "--rotation", "a rotation in degrees")
    tr = _in_range(translation_mm, 0.0, MAX_TRANSLATION_MM, "--translation", "a translation in mm")
    seed = _seed(seed)
    cams = camera_indices(cameras, scene)
    new = list(scene.cameras)
    per = {}
    for c in cams:
        new[c], axis, direction = perturb_camera(scene.cameras[c], rot, tr, _rng(seed, "calibration", c))
        per[scene.camera_names[c]] = {"axis": axis.tolist(), "direction": direction.tolist()}
    meta = dict(scene.metadata)
    meta.setdefault("true_cameras", [c.to_dict() for c in scene.true_cameras])
    out = replace(scene, cameras=tuple(new), metadata=meta)
    return out.recorded({"kind": "calibration", "seed": seed, "rotation_deg": rot, "translation_mm": tr,
                         "cameras": _names(scene, cams), "perturbation": per})


# --- occluders --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Occluder:
    """A solid in the world (mm): ``shape`` pillar (vertical cylinder on the floor: radius, height), box
    (on the floor, extents x, y, z before turning by ``yaw`` radians about its vertical axis) or blob (an
    ellipsoid standing on the floor: semi-axes x, y, z). ``path`` (T, 2) holds its floor position (x, y)
    in every frame (all rows equal for one that stands still)."""

    shape: str
    size: tuple
    path: np.ndarray = field(repr=False)
    yaw: float = 0.0

    def _local(self, origin: np.ndarray, d: np.ndarray, t: int):
        """Ray origin and directions in the solid's frame (centred on its floor position, turned back)."""
        x, y = self.path[t]
        c, s = np.cos(-self.yaw), np.sin(-self.yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return Rz @ (origin - np.array([x, y, GROUND_Z])), d @ Rz.T

    def contains(self, point: np.ndarray, t: int) -> bool:
        """Whether world ``point`` (mm) lies inside the solid at frame t."""
        p, _ = self._local(np.asarray(point, float), np.zeros((1, 3)), t)
        if self.shape == "pillar":
            r, h = self.size
            return bool(p[0] ** 2 + p[1] ** 2 <= r * r and 0 <= p[2] <= h)
        if self.shape == "box":
            sx, sy, sz = self.size
            return bool(abs(p[0]) <= sx / 2 and abs(p[1]) <= sy / 2 and 0 <= p[2] <= sz)
        rx, ry, rz = self.size
        return bool((p[0] / rx) ** 2 + (p[1] / ry) ** 2 + ((p[2] - rz) / rz) ** 2 <= 1.0)

    def depth(self, camera: Camera, t: int, rays: np.ndarray | None = None) -> np.ndarray:
        """Camera z (mm) of the solid's nearest surface in every pixel of ``camera``, (H, W) float64,
        inf where it is not seen. ``rays``: world directions (H, W, 3) with camera z = 1 (:func:`pixel_rays`)."""
        d = pixel_rays(camera) if rays is None else rays
        o, D = self._local(camera.center, d.reshape(-1, 3), t)
        s = {"pillar": _hit_cylinder, "box": _hit_box, "blob": _hit_ellipsoid}[self.shape](o, D, self.size)
        return s.reshape(d.shape[:2])

    def to_json(self) -> dict:
        still = bool(np.all(self.path == self.path[0]))
        return {"shape": self.shape, "size_mm": list(self.size), "yaw_deg": float(np.rad2deg(self.yaw)),
                "position_mm": self.path[0].tolist(), "moves": not still,
                **({} if still else {"path_mm": np.round(self.path, 2).tolist()})}


def pixel_rays(camera: Camera) -> np.ndarray:
    """World directions (H, W, 3) of the rays through every pixel centre, scaled to camera z = 1."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    return (pix @ np.linalg.inv(camera.K).T) @ camera.R  # R^T applied to each row


def _nearest(*cands) -> np.ndarray:
    s = np.stack(cands)
    s = np.where(np.isfinite(s) & (s > 1e-6), s, np.inf)
    return s.min(axis=0)


def _hit_cylinder(o, D, size):
    r, h = size
    a = D[:, 0] ** 2 + D[:, 1] ** 2
    b = 2 * (o[0] * D[:, 0] + o[1] * D[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - r * r
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        side = []
        for s in ((-b - sq) / (2 * a), (-b + sq) / (2 * a)):
            z = o[2] + s * D[:, 2]
            side.append(np.where((z >= 0) & (z <= h), s, np.inf))
        caps = []
        for zc in (0.0, h):
            s = (zc - o[2]) / D[:, 2]
            x, y = o[0] + s * D[:, 0], o[1] + s * D[:, 1]
            caps.append(np.where(x * x + y * y <= r * r, s, np.inf))
    return _nearest(*side, *caps)


def _hit_box(o, D, size):
    lo = np.array([-size[0] / 2, -size[1] / 2, 0.0])
    hi = np.array([size[0] / 2, size[1] / 2, size[2]])
    with np.errstate(invalid="ignore", divide="ignore"):
        t1, t2 = (lo - o) / D, (hi - o) / D
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmax >= tmin) & (tmax > 0), np.where(tmin > 0, tmin, np.inf), np.inf)


def _hit_ellipsoid(o, D, size):
    rad = np.asarray(size, float)
    centre = np.array([0.0, 0.0, rad[2]])
    oo, dd = (o - centre) / rad, D / rad
    a = (dd * dd).sum(axis=1)
    b = 2 * dd @ oo
    c = oo @ oo - 1.0
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        return _nearest((-b - sq) / (2 * a), (-b + sq) / (2 * a))


class BodyDepth:
    """Camera z (mm) of the body, 0 off the body, frames on demand: ``depth[frames]`` (a list of frame
    indices) -> (len(frames), C, H, W) float32, ``cameras`` a slice of the views. From the dataset's depth
    array, else rendered (the truth body, the true cameras; one renderer, opened on first use, until
    :meth:`release`), 16 frames per draw; the last ``cache`` frames read are kept (the occluder placement
    scores the same few frames many times)."""

    BLOCK = 16

    def __init__(self, scene: Scene, cameras: slice = slice(None), cache: int = 64):
        self.scene, self.cameras, self.cache = scene, cameras, int(cache)
        self._frames: dict[int, np.ndarray] = {}
        self._renderer = [None]  # shared with the camera views

    def for_cameras(self, cameras: slice) -> "BodyDepth":
        view = BodyDepth(self.scene, cameras, self.cache)
        view._frames, view._renderer = self._frames, self._renderer  # one cache of whole frames, one renderer
        return view

    def release(self) -> None:
        if self._renderer[0] is not None:
            self._renderer[0].release()
            self._renderer[0] = None

    def __enter__(self) -> "BodyDepth":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _read(self, ts: list[int]) -> None:
        todo = [t for t in ts if t not in self._frames]
        if not todo:
            return
        if "depth" in self.scene.arrays:
            got = np.asarray(self.scene.arrays["depth"][todo])
        else:
            if self._renderer[0] is None:
                from render.silhouettes import Renderer
                from scenes.body import get_body

                self._renderer[0] = Renderer(get_body(self.scene.metadata["subject"], coarse=False),
                                             list(self.scene.true_cameras))
            Y = self.scene.arrays["poses"]
            got = np.concatenate([self._renderer[0].render(Y[todo[i:i + self.BLOCK]], depth=True)["depth"]
                                  for i in range(0, len(todo), self.BLOCK)])
        for t, z in zip(todo, got):
            self._frames[t] = z

    def __getitem__(self, ts) -> np.ndarray:
        ts = [int(t) for t in ts]
        self._read(ts)
        out = np.stack([self._frames[t][self.cameras] for t in ts])
        for t in list(self._frames)[:max(0, len(self._frames) - self.cache)]:  # the oldest beyond the cache
            del self._frames[t]
        return out


def occlusion_masks(scene: Scene, occluders: list[Occluder], body_z, frames: tuple[int, int],
                    step: int = 1, frame_step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(cut (T', C, H', W') bool, occluded fraction (T', C)) over frames [a, b) every ``frame_step``, pixels
    every ``step``: silhouette pixels where an occluder is nearer to the camera than the body. A silhouette
    pixel with no body depth (added by noise) is cut wherever an occluder covers it. ``body_z[frames]`` gives
    the body's depth (:class:`BodyDepth`, or an array), read :attr:`BodyDepth.BLOCK` frames at a time."""
    a, b = frames
    ts = list(range(a, b, frame_step))
    sil = scene.silhouettes[ts][:, :, ::step, ::step]
    cut = np.zeros_like(sil)
    rays = [pixel_rays(cam)[::step, ::step] for cam in scene.true_cameras]
    for i0 in range(0, len(ts), BodyDepth.BLOCK):
        block = ts[i0:i0 + BodyDepth.BLOCK]
        bz = body_z[block][:, :, ::step, ::step]
        for c, cam in enumerate(scene.true_cameras):
            for j, t in enumerate(block):
                if not scene.observed[t, c]:
                    continue
                oz = np.full(rays[c].shape[:2], np.inf)
                for occ in occluders:
                    oz = np.minimum(oz, occ.depth(cam, t, rays[c]))
                i = i0 + j
                cut[i, c] = sil[i, c] & np.isfinite(oz) & ((bz[j, c] <= 0) | (oz < bz[j, c]))
    area = sil.reshape(*sil.shape[:2], -1).sum(axis=2)
    frac = np.divide(cut.reshape(*cut.shape[:2], -1).sum(axis=2), area, out=np.zeros(area.shape), where=area > 0)
    return cut, frac


def _body_track(scene: Scene) -> np.ndarray:
    return np.asarray(scene.arrays["poses"][:, 0:2], float)


def auto_occluder(scene: Scene, shape: str, size: tuple, camera: int, cover: float, distance: float,
                  follow: bool, frames: tuple[int, int], body_z: np.ndarray, side: float = 1.0) -> tuple:
    """An occluder between ``camera`` and the body covering about ``cover`` of the body in that camera
    (mean over ``frames``): on the floor at ``distance`` of the way from the camera to the body (0 at the
    camera, 1 at the body), moved sideways (perpendicular to that line, to the camera's right for
    ``side`` +1) by the offset that meets ``cover`` (bisection at a quarter of the resolution). ``follow``:
    it keeps that place relative to the body in every frame; else it stands where the body is on
    average. Returns (Occluder, offset mm, max coverage)."""
    cam = scene.true_cameras[camera]
    a, b = frames
    body = _body_track(scene)
    centre = cam.center[:2]
    ref = body if follow else np.tile(body[a:b].mean(axis=0), (len(body), 1))
    line = ref - centre
    unit = line / np.linalg.norm(line, axis=1, keepdims=True)
    perp = side * np.stack([-unit[:, 1], unit[:, 0]], axis=1)
    base = centre + distance * line
    yaw = np.arctan2(unit[:, 1], unit[:, 0])

    def make(offset: float) -> Occluder:
        return Occluder(shape, tuple(size), base + offset * perp, float(yaw[a]))

    step = 4 if min(cam.width, cam.height) >= 120 else 1
    fstep = max(1, (b - a) // 12)

    def coverage(offset: float) -> float:
        one = replace(scene, true_cameras=(cam,), arrays={
            "silhouettes": scene.silhouettes[:, camera:camera + 1], "observed": scene.observed[:, camera:camera + 1]})
        _, frac = occlusion_masks(one, [make(offset)], body_z.for_cameras(slice(camera, camera + 1)), frames, step,
                                  fstep)
        return float(frac[:, 0].mean())

    top = coverage(0.0)
    if top < cover:
        raise ValueError(f"--cover: a {shape} of size {', '.join(f'{v:g}' for v in size)} mm at --distance "
                         f"{distance:g} covers at most {top:.2f} of the body in {cam.name}; give a larger --size "
                         f"or a larger --distance")
    lo, hi = 0.0, 500.0
    while coverage(hi) > cover and hi < 20000:
        lo, hi = hi, 2 * hi
    for _ in range(18):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if coverage(mid) > cover else (lo, mid)
    offset = 0.5 * (lo + hi)
    return make(offset), offset, top


def occluder(scene: Scene, shape: str = "pillar", size=None, position=None, velocity=(0.0, 0.0), yaw_deg: float = 0.0,
             place: str = "position", camera=None, cover: float = 0.25, distance: float = 0.5, follow: bool = False,
             frames=None, seed: int = 0) -> Scene:
    """3-D occluder(s) cut the silhouettes where they stand in front of the body (depth test per pixel).

    ``place="position"``: one ``shape`` at floor ``position`` (x, y) mm moving at ``velocity`` (mm/s).
    ``place="auto"``: one per camera in ``camera`` (names or indices), between that camera and the body,
    covering about ``cover`` of the body there (:func:`auto_occluder`). Frames outside ``frames`` are
    left as they are. Records the occluded fraction per frame and camera.
    """
    if shape not in OCCLUDER_SHAPES:
        raise ValueError(f"--shape: expected one of {', '.join(OCCLUDER_SHAPES)}, got {shape!r}")
    want = len(OCCLUDER_SIZES[shape])
    size = OCCLUDER_SIZES[shape] if size is None else tuple(float(v) for v in size)
    if len(size) != want or not all(np.isfinite(v) and v > 0 for v in size):
        raise ValueError(f"--size: a {shape} takes {want} positive sizes in mm "
                         f"({', '.join(f'{v:g}' for v in OCCLUDER_SIZES[shape])} by default), got {size}")
    seed = _seed(seed)
    a, b = frame_range(frames, scene.n_frames)
    fps = float(scene.metadata.get("fps", 30.0))
    with BodyDepth(scene) as body_z:  # read or rendered on demand, its renderer released at the end
        if place == "position":
            if position is None or len(position) != 2 or not all(np.isfinite(float(v)) for v in position):
                raise ValueError(f"--position: expected X,Y on the floor in mm, got {position!r}")
            if len(velocity) != 2 or not all(np.isfinite(float(v)) for v in velocity):
                raise ValueError(f"--velocity: expected VX,VY in mm/s, got {velocity!r}")
            T = scene.n_frames
            path = np.asarray(position, float) + np.arange(T)[:, None] / fps * np.asarray(velocity, float)
            occs = [Occluder(shape, size, path, np.deg2rad(float(yaw_deg)))]
            placement = {"place": "position", "velocity_mm_s": [float(v) for v in velocity]}
        elif place == "auto":
            cover = _in_range(cover, 0.0, 1.0, "--cover", "the fraction of the body to cover")
            distance = _in_range(distance, 0.05, 0.95, "--distance", "the fraction of the way from the camera to the body")
            cams = camera_indices(camera, scene, "--camera")
            occs, placement = [], {"place": "auto", "cover": cover, "distance": distance, "follow": bool(follow),
                                   "per_camera": {}}
            for k, c in enumerate(cams):
                occ, offset, top = auto_occluder(scene, shape, size, c, cover, distance, follow, (a, b), body_z,
                                                 side=1.0 if k % 2 == 0 else -1.0)
                occs.append(occ)
                placement["per_camera"][scene.camera_names[c]] = {"offset_mm": offset, "max_cover": top}
        else:
            raise ValueError(f"--place: expected 'position' or 'auto', got {place!r}")
        for occ in occs:
            for cam in scene.true_cameras:
                for t in range(a, b):
                    if occ.contains(cam.center, t):
                        raise ValueError(f"--position: the {shape} at ({occ.path[t][0]:.0f}, {occ.path[t][1]:.0f}) mm "
                                         f"contains camera {cam.name} (frame {t}); place it away from the cameras")
        cut, frac = occlusion_masks(scene, occs, body_z, (a, b))
    sil = scene.silhouettes.copy()
    sil[a:b] &= ~cut
    out = scene.with_silhouettes(sil)
    full = np.zeros(scene.observed.shape)
    full[a:b] = frac
    return out.recorded({"kind": "occluder", "seed": seed, "frames": [a, b], "occluders": [o.to_json() for o in occs],
                         **placement, "occluded_fraction": np.round(full, 5).tolist(),
                         "mean_occluded_fraction": {n: float(frac[:, c].mean()) for c, n in enumerate(scene.camera_names)}})


# --- ambiguity --------------------------------------------------------------------------------------
def mirror_iou(scene: Scene) -> np.ndarray:
    """IoU (T, C) between the clean silhouette of every true pose and that of its left/right mirror
    (``scenes.layout.mirror``), rendered with the truth body and the true cameras; 1 where both are empty."""
    from render.silhouettes import Renderer
    from scenes.body import get_body

    Y = layout.mirror(scene.arrays["poses"])
    clean = scene.clean
    iou = np.ones(clean.shape[:2])
    with Renderer(get_body(scene.metadata["subject"], coarse=False), list(scene.true_cameras)) as r:
        for i in range(0, len(Y), 16):
            m = r.render(Y[i:i + 16])["silhouette"]
            c = clean[i:i + 16]
            inter = (m & c).reshape(*m.shape[:2], -1).sum(axis=2)
            union = (m | c).reshape(*m.shape[:2], -1).sum(axis=2)
            iou[i:i + 16] = np.divide(inter, union, out=np.ones(inter.shape), where=union > 0)
    return iou


def ambiguity(scene: Scene, min_iou: float = 0.8, frames=None, min_views: int = 1, seed: int = 0) -> Scene:
    """Frames where the silhouettes cannot tell left from right: in ``frames``, the frames with at least
    ``min_views`` observed views whose mirror IoU (:func:`mirror_iou`) is at least ``min_iou``; on those
    frames only those views are kept (the others are not observed). Records the IoU of every view and
    the chosen frames."""
    min_iou = _in_range(min_iou, 0.0, 1.0, "--min-iou", "an IoU")
    if int(min_views) < 1 or int(min_views) > len(scene.cameras):
        raise ValueError(f"--min-views: expected 1..{len(scene.cameras)} views, got {min_views}")
    a, b = frame_range(frames, scene.n_frames)
    iou = mirror_iou(scene)
    keep = (iou >= min_iou) & scene.observed
    chosen = [t for t in range(a, b) if keep[t].sum() >= int(min_views)]
    obs = scene.observed.copy()
    obs[chosen] = keep[chosen]
    out = scene.with_silhouettes(scene.silhouettes, obs)
    return out.recorded({"kind": "ambiguity", "seed": _seed(seed), "frames": [a, b], "min_iou": min_iou,
                         "min_views": int(min_views), "chosen_frames": chosen,
                         "kept_views": {int(t): _names(scene, list(np.nonzero(keep[t])[0])) for t in chosen},
                         "iou": np.round(iou, 5).tolist()})


# --- datasets in, datasets out ----------------------------------------------------------------------
INJECTORS = {"blackout": blackout, "occluder": occluder, "ambiguity": ambiguity, "noise": noise,
             "calibration": calibration}


def apply(kind: str, scene: Scene, **options) -> Scene:
    """Apply injector ``kind`` (:data:`KINDS`) to a scene (in memory); returns the new scene."""
    if kind not in INJECTORS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    return INJECTORS[kind](scene, **options)


def write_scene(scene: Scene, out, source, overwrite: bool = False) -> Path:
    """Write ``scene`` as a dataset at ``out`` (atomic, through tools.dataset.DatasetWriter)."""
    from tools import dataset as ds_mod

    keep = {k: v for k, v in scene.metadata.items() if k not in ("format", "format_version", "frames", "cameras",
                                                                  "resolution", "chunk_frames", "arrays")}
    keep["injected_from"] = str(source)
    chunk = int(scene.metadata.get("chunk_frames", 16))
    h = hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode())
    h.update(cameras_to_json(list(scene.cameras)).encode())
    for name in sorted(scene.arrays):  # frame blocks, in order: the digest of the whole array's bytes
        arr = scene.arrays[name]
        for a in range(0, scene.n_frames, chunk):
            h.update(np.ascontiguousarray(arr[a:a + chunk]).tobytes())
    A = scene.arrays
    writer = ds_mod.DatasetWriter(out, n_frames=scene.n_frames, cameras=list(scene.cameras), metadata=keep,
                                  key=h.hexdigest(), depth="depth" in A, parts="parts" in A, chunk=chunk,
                                  overwrite=overwrite, injected=True)
    try:
        for a, b in writer.pending():
            writer.write_chunk(a, b, {k: v[a:b] for k, v in A.items()})
    except BaseException:
        writer.abort()
        raise
    return writer.commit()


def inject(kind: str, dataset, out, overwrite: bool = False, **options) -> Path:
    """Library entry of `gidrmbo inject KIND DATASET --out DATASET2`: read ``dataset``, apply the injector
    with ``options`` (its keyword arguments), write ``out``. Every option is checked before ``out`` is made;
    ``out`` may not be ``dataset`` itself."""
    from tools.dataset import open_dataset

    src, dst = Path(dataset), Path(out)
    if kind not in INJECTORS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    ds = open_dataset(src)
    if dst.resolve() == src.resolve():
        raise ValueError(f"--out: {dst} is the input dataset; injectors never modify their input")
    if dst.exists() and not overwrite:
        raise FileExistsError(f"--out: {dst} already exists (use --overwrite to replace it)")
    scene = apply(kind, scene_from_dataset(ds), **options)
    return write_scene(scene, dst, src, overwrite=overwrite)


def injections(ds) -> list[dict]:
    """The injection records of a dataset (``metadata["injections"]``), oldest first."""
    return list(ds.metadata.get("injections", []))


__all__ = ["KINDS", "NOISE_KINDS", "NOISE_STRENGTH", "OCCLUDER_SHAPES", "Scene", "Occluder", "scene_from_dataset",
           "blackout", "noise", "calibration", "occluder", "ambiguity", "mirror_iou", "shadow_mask", "apply",
           "write_scene", "inject", "injections", "pixel_rays", "occlusion_masks", "auto_occluder", "BodyDepth",
           "LAZY_ARRAYS"]
