"""`generate_dataset`: render a scene or a motion file into a dataset directory (tools.dataset),
in this process or on Dask workers (tools.parallel); the one entry of `gidrmbo generate` and `demo`.

    from tools.generation import generate_dataset
    generate_dataset("runs/walk", scene="walk-loop", frames=100, resolution=(320, 240))
    generate_dataset("runs/take", motion="take.bvh", workers=4)   # 4 local worker processes
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes import atomic, layout
from scenes.cameras import get_rig
from scenes.motion import Motion
from scenes.skeleton import Skeleton, get_subject
from tools import dataset as ds_mod
from tools.sources import load_motion_file

PROCEDURAL_ATTRIBUTION = "procedural motion: gidrmbo scenes.gait (no captured data)"
MAX_SIDE_PX = ds_mod.MAX_SIDE_PX


@dataclass(frozen=True)
class Generated:
    """What :func:`generate_dataset` wrote: the dataset's path, its size and where it came from."""

    path: Path
    frames: int
    cameras: int
    resolution: tuple
    subject: str
    source: str  # the scene's name or the motion file's path


def resolve_motion(scene: str | None, motion: str | None, subject: str | None, frames: int | None,
                   fps: float | None, seed: int) -> Motion:
    """The motion to render (validated), from a named scene or a motion file."""
    if (scene is None) == (motion is None):
        raise ValueError("generate: give exactly one of --scene and --motion")
    if frames is not None and frames < 1:
        raise ValueError(f"--frames: expected a positive number of frames, got {frames}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"--fps: expected a positive frame rate, got {fps}")
    if subject is not None:
        get_subject(subject)
    if scene is not None:
        from scenes.presets import make_scene

        return make_scene(scene, frames=frames, fps=fps or 60.0, subject=subject or "S1", seed=seed)
    m = load_motion_file(motion, fps, subject)
    if subject is not None:
        m.subject = subject
    get_subject(m.subject)
    if frames is not None:
        if frames > len(m):
            raise ValueError(f"--frames: {motion} has {len(m)} frames, asked for {frames}")
        m = m.window(0, frames)
    return m


def generate_dataset(out, *, scene: str | None = None, motion=None, subject: str | None = None,
                     frames: int | None = None, fps: float | None = None, cameras: str = "humaneva3",
                     resolution: tuple = (640, 480), seed: int = 0, depth: bool = False, parts: bool = False,
                     chunk: int = 16, overwrite: bool = False, workers: int = 1, scheduler: str | None = None,
                     progress: bool = True, command_line: str | None = None) -> Generated:
    """Render ``scene`` (a name of scenes.presets) or ``motion`` (a motion file) seen by the rig
    ``cameras`` (a rig name or a camera JSON file) at ``resolution`` (width, height px) into the
    dataset ``out``. ``workers > 1`` or a ``scheduler`` address renders on Dask workers
    (tools.parallel), else in this process; both write the same bits and resume each other's
    ``out.partial``. Every input is checked before anything is created on disk; ``out`` is locked
    while it is written. ``command_line`` is recorded in the metadata (default: this call)."""
    from tools import __version__
    from tools import parallel

    out = Path(out)
    w, h = (int(v) for v in resolution)
    if not (0 < w <= MAX_SIDE_PX and 0 < h <= MAX_SIDE_PX):
        raise ValueError(f"--resolution: width and height must be in 1..{MAX_SIDE_PX} px, got {w}x{h}")
    rig = get_rig(cameras, w, h)
    if chunk < 1:
        raise ValueError(f"--chunk: expected a positive number of frames, got {chunk}")
    if workers < 1:
        raise ValueError(f"--workers: expected a positive number of worker processes, got {workers}")
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out}: already exists (use --overwrite to replace it)")
    m = resolve_motion(scene, motion, subject, frames, fps, seed)
    Y = layout.validate_poses(m.poses, where="poses")
    from scenes.body import get_body

    body = get_body(m.subject, coarse=False)
    if scene:
        source = {"type": "scene", "name": scene, "description": m.source}
        attributions = [str(a) for a in np.atleast_1d(m.meta.get("attribution", []))] or [PROCEDURAL_ATTRIBUTION]
    else:
        source = {"type": "motion", "path": str(motion), "sha256": atomic.sha256_file(motion), "source": m.source}
        attributions = [str(a) for a in np.atleast_1d(m.meta.get("attribution", []))]
    if m.subject == "MH":  # the body itself is third-party data
        from scenes.assets import attributions as asset_attributions

        attributions.append(asset_attributions()["makehuman"]["attribution"])
    params = {"subject": m.subject, "fps": m.fps, "depth": bool(depth), "parts": bool(parts), "chunk": chunk,
              "body_triangles": body.n_triangles, "layout": layout.LAYOUT_VERSION, "software": __version__}
    key = ds_mod.fingerprint(Y, rig, params)
    metadata = {
        "software_version": __version__, "layout_version": layout.LAYOUT_VERSION, "seed": int(seed),
        "command_line": command_line or f"tools.generation.generate_dataset({str(out)!r}, ...)",
        "subject": m.subject, "fps": m.fps, "source": source, "motion_meta": _jsonable(m.meta),
        "camera_rig": str(cameras), "body": {"subject": m.subject, "coarse": False, "triangles": body.n_triangles},
        "units": {"length": "mm", "angle": "rad", "image": "px"}, "attributions": attributions,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if workers > 1 or scheduler:  # Dask: no GL context in this process (workers are spawned)
        parallel.generate_parallel(out, Y, subject=m.subject, cameras=rig, metadata=metadata, key=key, depth=depth,
                                   parts=parts, chunk=chunk, overwrite=overwrite, workers=workers,
                                   scheduler=scheduler, progress=progress)
    else:
        _generate_here(out, Y, body, Skeleton.from_subject(m.subject), rig, metadata, key, depth, parts, chunk,
                       overwrite, progress)
    return Generated(out, len(Y), len(rig), (w, h), m.subject, str(source.get("name") or source.get("path")))


def _generate_here(out, Y, body, skeleton, rig, metadata, key, depth, parts, chunk, overwrite, progress) -> None:
    """The in-process path: one renderer (GL context) here, chunks written in order."""
    from tqdm import tqdm

    from render.silhouettes import Renderer
    from tools.parallel import render_chunk

    try:
        renderer = Renderer(body, rig)
    except RuntimeError as exc:  # no EGL display: the context's message names the packages
        raise ValueError(str(exc).splitlines()[0]) from None
    try:
        with ds_mod.DatasetWriter(out, n_frames=len(Y), cameras=rig, metadata=metadata, key=key, depth=depth,
                                  parts=parts, chunk=chunk, overwrite=overwrite) as writer:
            ds_mod.report_start(writer)
            pending = writer.pending()
            with tqdm(total=len(Y), initial=len(Y) - sum(b - a for a, b in pending), unit="frame", desc="generate",
                      disable=(not progress) or None) as bar:
                for a, b in pending:
                    writer.write_chunk(a, b, render_chunk(renderer, skeleton, rig, Y[a:b], depth, parts))
                    bar.update(b - a)
            writer.commit()
    finally:
        renderer.release()


def _jsonable(obj):
    """Motion meta made JSON-safe (numpy scalars/arrays to Python)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
