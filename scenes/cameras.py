"""Calibrated pinhole cameras in the OpenCV convention, JSON in and out, the built-in rigs.

``x_cam = R @ x_world + t`` (mm); camera axes x right, y down, z forward; pixel ``(u, v)`` has its
centre at integer coordinates, so the image spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.
Distortion coefficients are stored and round-tripped but ignored by projection and rendering.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import atomic
from scenes.jsonio import read_json


@dataclass(frozen=True)
class Camera:
    name: str
    K: np.ndarray = field(repr=False)  # (3, 3) intrinsics, px
    R: np.ndarray = field(repr=False)  # (3, 3) world -> camera rotation
    t: np.ndarray = field(repr=False)  # (3,) translation, mm
    width: int = 640
    height: int = 480
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5), repr=False)

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "R", np.asarray(self.R, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))
        object.__setattr__(self, "dist", np.asarray(self.dist, dtype=np.float64).reshape(-1))

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world mm."""
        return -self.R.T @ self.t

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.width, self.height)

    def to_camera(self, X) -> np.ndarray:
        """World points (..., 3) -> camera coordinates (..., 3), mm."""
        return np.asarray(X, dtype=np.float64) @ self.R.T + self.t

    def project(self, X) -> np.ndarray:
        """World points (..., 3) mm -> pixel coordinates (..., 2) (u right, v down)."""
        Xc = self.to_camera(X)
        uvw = Xc @ self.K.T
        return uvw[..., :2] / uvw[..., 2:3]

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera at another resolution (pixel-centre convention kept exact)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(self.name, K, self.R, self.t, int(width), int(height), self.dist)

    def opengl_projection(self, near: float = 100.0, far: float = 20000.0) -> np.ndarray:
        """4x4 matrix from OpenCV camera coordinates (mm) to GL clip space, derived exactly from K.

        NDC x = (2u + 1)/w - 1 and NDC y = (2v + 1)/h - 1, so GL framebuffer row ``v`` is image row
        ``v`` (no flip on read-back) and rasterisation samples at pixel centres. ``clip w = z_cam``.
        Because the image y axis points down, front faces (CCW seen from outside) are CW in
        window coordinates: set ``ctx.front_face = 'cw'``.
        """
        fx, s, cx = self.K[0]
        fy, cy = self.K[1, 1], self.K[1, 2]
        w, h = self.width, self.height
        P = np.zeros((4, 4))
        P[0] = (2 * fx / w, 2 * s / w, (2 * cx + 1 - w) / w, 0)
        P[1] = (0, 2 * fy / h, (2 * cy + 1 - h) / h, 0)
        P[2] = (0, 0, (far + near) / (far - near), -2 * far * near / (far - near))
        P[3] = (0, 0, 1, 0)
        return P

    def view_matrix(self) -> np.ndarray:
        """4x4 world -> camera (OpenCV axes) matrix."""
        V = np.eye(4)
        V[:3, :3] = self.R
        V[:3, 3] = self.t
        return V

    def to_dict(self) -> dict:
        return {"name": self.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                "R": self.R.tolist(), "t": self.t.tolist(), "dist": self.dist.tolist()}


def look_at(name: str, eye, target, fov_x_deg: float = 50.0, width: int = 640, height: int = 480) -> Camera:
    """A camera at ``eye`` (mm) looking at ``target`` (mm), world z up, square pixels."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError(f"camera {name}: look_at needs a target away from the eye (both at {eye.tolist()})")
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"camera {name}: look_at needs a viewing direction that is not vertical "
                         f"(eye {eye.tolist()}, target {target.tolist()})")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down
    R = np.stack([x, y, z])
    f = (width / 2) / math.tan(math.radians(fov_x_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    return Camera(name, K, R, -R @ eye, width, height)


def humaneva3(width: int = 640, height: int = 480) -> list[Camera]:
    """The default 3-camera rig: ~4.5 m from the centre of a 4 m x 4 m area, 1.6-1.9 m high,
    ~50 deg horizontal field of view, not evenly spaced (C1 and C2 are 75 deg apart, the others 140 and 145)."""
    target = (0.0, 0.0, 1000.0)
    specs = [("C1", 0.0, 4600.0, 1750.0), ("C2", 75.0, 4300.0, 1600.0), ("C3", 220.0, 4800.0, 1900.0)]
    cams = []
    for name, az, dist, z in specs:
        a = math.radians(az)
        eye = (dist * math.cos(a), dist * math.sin(a), z)
        cams.append(look_at(name, eye, target, 50.0, 640, 480))
    return [c.scaled(width, height) if (width, height) != (640, 480) else c for c in cams]


RIGS = {"humaneva3": humaneva3}


def get_rig(name: str, width: int = 640, height: int = 480) -> list[Camera]:
    if name in RIGS:
        return RIGS[name](width, height)
    if os.path.exists(name):
        cams = load_cameras(name)
        return [c if c.resolution == (width, height) else c.scaled(width, height) for c in cams]
    raise KeyError(f"cameras: unknown rig {name!r}; expected one of {', '.join(RIGS)} or a camera JSON file")


# --- JSON -----------------------------------------------------------------------------------------
MAX_CAMERAS = 64  # cameras in one file
MAX_SIDE_PX = 65536  # image width / height (px)
MAX_FOCAL_PX = 1e7  # |entries of K| (px)
MAX_DISTANCE_MM = 1e7  # |t|: 10 km


def _field(d: dict, key: str, where: str, shape: tuple, bound: float, unit: str):
    if key not in d:
        raise ValueError(f"{where}: missing field '{key}'")
    try:
        arr = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where}: field '{key}' must be a numeric array of shape {shape}") from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ValueError(f"{where}: field '{key}' must be a finite array of shape {shape}, got shape {arr.shape}")
    if np.abs(arr).max() > bound:
        raise ValueError(f"{where}: field '{key}' has an entry beyond +-{bound:g} {unit}")
    return arr


def _side(d: dict, key: str, where: str) -> int:
    if key not in d:
        raise ValueError(f"{where}: missing field '{key}'")
    v = d[key]
    ok = not isinstance(v, bool) and (isinstance(v, int) or (isinstance(v, float) and math.isfinite(v) and v == int(v)))
    if not ok or not 0 < v <= MAX_SIDE_PX:
        text = repr(v) if not isinstance(v, int) or abs(v) < 10**30 else f"an integer of {len(str(abs(v)))} digits"
        raise ValueError(f"{where}: field '{key}' must be an integer in 1..{MAX_SIDE_PX} (px), got {text[:60]}")
    return int(v)


def camera_from_dict(d: dict, where: str = "camera") -> Camera:
    """A camera from its JSON object; every field checked (one ValueError naming ``where`` and the
    field): width and height integers in 1..MAX_SIDE_PX, K upper triangular with fx, fy > 0 and
    entries within MAX_FOCAL_PX, R a rotation, t within MAX_DISTANCE_MM, dist at most 14 finite numbers."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object with name, width, height, K, R, t")
    name = d.get("name", where)
    if not isinstance(name, str) or len(name) > 200:
        raise ValueError(f"{where}: field 'name' must be a string of at most 200 characters")
    width, height = _side(d, "width", where), _side(d, "height", where)
    K = _field(d, "K", where, (3, 3), MAX_FOCAL_PX, "px")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or np.any(K[1:, 0] != 0) or K[2, 1] != 0:
        raise ValueError(f"{where}: field 'K' must be upper triangular with fx, fy > 0 and K[2][2] = 1")
    R = _field(d, "R", where, (3, 3), 1.0 + 1e-6, "")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{where}: field 'R' must be a rotation matrix (orthonormal, det +1)")
    t = _field(d, "t", where, (3,), MAX_DISTANCE_MM, "mm")
    dist = np.zeros(5)
    if "dist" in d:
        try:
            dist = np.asarray(d["dist"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            dist = None
        if dist is None or dist.size > 14 or not np.isfinite(dist).all() or np.abs(dist).max(initial=0) > 1e6:
            raise ValueError(f"{where}: field 'dist' must be a list of at most 14 finite OpenCV distortion "
                             f"coefficients (|k| <= 1e6), got {str(d['dist'])[:60]}")
    return Camera(name, K, R, t, width, height, dist)


def cameras_to_json(cameras: list[Camera]) -> str:
    return json.dumps({"format": "gidrmbo-cameras", "version": 1, "units": "mm",
                       "convention": "opencv: x_cam = R x_world + t; pixel centres at integers",
                       "cameras": [c.to_dict() for c in cameras]}, indent=2)


def save_cameras(cameras: list[Camera], path) -> None:
    atomic.write_text(path, cameras_to_json(cameras))


def load_cameras(path) -> list[Camera]:
    path = Path(path)
    data = read_json(path, "no such camera file")
    items = data.get("cameras") if isinstance(data, dict) else data
    if not isinstance(items, list) or not 0 < len(items) <= MAX_CAMERAS:
        raise ValueError(f"{path}: field 'cameras' must be a list of 1..{MAX_CAMERAS} camera objects")
    return [camera_from_dict(c, f"{path}: cameras[{i}]") for i, c in enumerate(items)]
