"""Parallel dataset generation on Dask (dask.distributed): one task per chunk (frame range).

Each task renders one chunk in a worker process and writes it straight into the shared Zarr store
in ``DIR.partial`` (chunks are independent objects); the calling process owns ``progress.json``,
records chunks as their futures complete, and renames ``DIR.partial`` to ``DIR`` at the end. An
interrupted run therefore resumes with only the missing chunks, with any number of workers. The
arrays are bit-for-bit those of the in-process path (same chunks, same renderer).

    from tools.parallel import generate_parallel
    generate_parallel("walk", Y, subject="S1", cameras=humaneva3(640, 480), metadata=meta, key=key,
                      workers=8)                          # a LocalCluster of 8 spawned processes
    generate_parallel(..., scheduler="tcp://host:8786")   # workers on many machines

Workers are separate processes started with ``spawn`` (never ``fork``: a GL context must not cross
a fork); each keeps one cached :class:`render.silhouettes.Renderer` per body, camera rig and thread,
so its EGL context is created once per worker, not once per chunk. With a remote scheduler every
worker must have gidrmbo installed and see ``DIR.partial`` at the same absolute path (a shared file
system). Workers are spawned, so a script that calls :func:`generate_parallel` must guard its entry
point with ``if __name__ == "__main__":``.
"""
from __future__ import annotations

import contextlib
import os
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.cameras import Camera, cameras_to_json
from tools import dataset as ds_mod

CONNECT_TIMEOUT_S = 10.0  # how long to wait for a --scheduler to answer (s)
START_METHODS = ("spawn", "forkserver")  # process start methods that are safe with GL contexts
_PROCESS_TOKEN = os.urandom(8).hex()  # differs in every freshly started (not forked) process


@dataclass(frozen=True)
class RenderJob:
    """What a worker needs to render chunks: the body's subject, the camera rig (and its JSON, the
    exact Renderer cache key) and which images to keep."""

    subject: str
    cameras: tuple
    cameras_json: str
    depth: bool = False
    parts: bool = False
    coarse: bool = False

    @classmethod
    def make(cls, subject: str, cameras: list[Camera], depth: bool = False, parts: bool = False,
             coarse: bool = False) -> "RenderJob":
        return cls(subject, tuple(cameras), cameras_to_json(list(cameras)), bool(depth), bool(parts), bool(coarse))


def render_chunk(renderer, skeleton, cameras: list[Camera], Y: np.ndarray, depth: bool, parts: bool) -> dict:
    """All arrays of one frame range: poses, markers (3D mm and 2D px) and the rendered images."""
    from scenes.skeleton import markers

    img = renderer.render(Y, depth=depth, parts=parts)
    m3 = markers(Y, skeleton)
    out = {"poses": Y, "markers3d": m3, "markers2d": np.stack([c.project(m3) for c in cameras], axis=1),
           "silhouettes": img["silhouette"]}
    if depth:
        out["depth"] = img["depth"]
    if parts:
        out["parts"] = img["parts"]
    return out


# --- worker side ------------------------------------------------------------------------------------
_CACHE: dict = {}  # thread id -> (key, renderer, skeleton, cameras); one GL context per worker thread
_CACHE_LOCK = threading.Lock()
_CREATED = [0]  # renderers (GL contexts) this process has created


def worker_renderer(job: RenderJob):
    """This process's (and thread's) cached (renderer, skeleton, cameras) for ``job``; a job for another
    body or rig releases the previous renderer first. EGL contexts are current per thread."""
    from render.silhouettes import Renderer
    from scenes.body import get_body
    from scenes.skeleton import Skeleton

    key = (job.subject, job.coarse, job.cameras_json)
    tid = threading.get_ident()
    with _CACHE_LOCK:
        hit = _CACHE.get(tid)
    if hit is not None and hit[0] == key:
        return hit[1:]
    if hit is not None:
        hit[1].release()
    cameras = list(job.cameras)
    renderer = Renderer(get_body(job.subject, coarse=job.coarse), cameras)
    _CREATED[0] += 1
    entry = (key, renderer, Skeleton.from_subject(job.subject), cameras)
    with _CACHE_LOCK:
        _CACHE[tid] = entry
    return entry[1:]


def render_and_store(job: RenderJob, store: ds_mod.ChunkStore, start: int, stop: int,
                     Y: np.ndarray) -> tuple[int, int]:
    """Dask task: render poses ``Y`` (frames [start, stop)) and write them as one chunk of ``store``."""
    renderer, skeleton, cameras = worker_renderer(job)
    store.write(start, stop, render_chunk(renderer, skeleton, cameras, Y, job.depth, job.parts))
    return start, stop


def _worker_probe() -> dict:
    """Facts about a worker process (for checks): pid, start token, cached and created renderers."""
    return {"pid": os.getpid(), "token": _PROCESS_TOKEN, "cached": len(_CACHE), "created": _CREATED[0]}


# --- client side ------------------------------------------------------------------------------------
def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


@contextlib.contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None):
    """A dask.distributed Client: connected to ``scheduler`` (e.g. tcp://host:8786) if given, else on
    a LocalCluster of ``workers`` spawned processes with one thread each. Closed on exit.

    Raises ValueError naming --scheduler if the address is malformed or the scheduler does not answer
    within :data:`CONNECT_TIMEOUT_S` seconds.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        from distributed.comm import resolve_address

        hint = "expected the address of a running dask.distributed scheduler, e.g. tcp://host:8786"
        try:
            resolve_address(scheduler)  # syntax, scheme and host name, before any connection attempt
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"--scheduler: invalid address {scheduler!r} ({_first_line(exc)}); {hint}") from None
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(f"--scheduler: cannot connect to {scheduler!r} ({_first_line(exc)}); {hint}") from None
        with client:
            yield client
        return
    if workers < 1:
        raise ValueError(f"--workers: expected a positive number of worker processes, got {workers}")
    method = dask.config.get("distributed.worker.multiprocessing-method", "spawn")
    if method not in START_METHODS:  # fork would copy the parent's GL state into the workers
        method = "spawn"
    with dask.config.set({"distributed.worker.multiprocessing-method": method}):
        try:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
        except RuntimeError as exc:  # typically a script without a __main__ guard, re-run by spawn
            raise RuntimeError(f"cannot start {workers} local Dask worker processes ({_first_line(exc)}); "
                               "workers are spawned, so a script that calls this must guard its entry point "
                               "with `if __name__ == '__main__':`") from exc
    with cluster, Client(cluster, set_as_default=False) as client:
        yield client


def fill_parallel(writer: ds_mod.DatasetWriter, job: RenderJob, Y: np.ndarray, client, *,
                  progress: bool = True) -> list[tuple[int, int]]:
    """Render and store every pending chunk of ``writer`` on ``client``'s workers; the writer records
    each chunk as it completes (so an interruption keeps the finished ones). Returns the rendered
    frame ranges, in completion order."""
    from distributed import as_completed
    from tqdm import tqdm

    pending = writer.pending()
    store = writer.store()
    done_frames = writer.n_frames - sum(b - a for a, b in pending)
    futures = [client.submit(render_and_store, job, store, a, b, np.ascontiguousarray(Y[a:b]),
                             key=f"gidrmbo-chunk-{writer.key[:12]}-{a}-{b}", pure=False)
               for a, b in pending]
    rendered = []
    try:
        with tqdm(total=writer.n_frames, initial=done_frames, unit="frame", desc="generate",
                  disable=(not progress) or None) as bar:
            for fut in as_completed(futures, loop=client.loop):
                try:
                    a, b = fut.result()
                except RuntimeError as exc:
                    if "OpenGL" in str(exc) or "EGL" in str(exc):  # a worker cannot open a GL context
                        raise ValueError(_first_line(exc)) from None
                    raise
                writer.mark_done(a, b)
                rendered.append((a, b))
                bar.update(b - a)
    finally:
        client.cancel([f for f in futures if not f.done()])
    return rendered


def generate_parallel(out, poses: np.ndarray, *, subject: str, cameras: list[Camera], metadata: dict,
                      key: str | None = None,
                      depth: bool = False, parts: bool = False, chunk: int = 16, overwrite: bool = False,
                      workers: int = 2, scheduler: str | None = None, client=None,
                      progress: bool = True) -> Path:
    """Write the dataset of ``poses`` (T, 40) seen by ``cameras`` to ``out`` with Dask workers.

    ``metadata`` and ``key`` as for :class:`tools.dataset.DatasetWriter` (``gidrmbo generate`` passes
    the key of its in-process path, so either can resume the other's ``out.partial``; default: the
    fingerprint of poses, cameras, subject, images and chunking). Uses ``client`` if given, else
    :func:`dask_client` (``workers`` local processes, or the workers of ``scheduler``). Nothing is
    created on disk before the workers are reachable. Returns ``out``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if key is None:
        key = ds_mod.fingerprint(poses, cameras, {"subject": subject, "depth": bool(depth), "parts": bool(parts),
                                                  "chunk": int(chunk)})
    job = RenderJob.make(subject, cameras, depth, parts)
    ctx = contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler)
    with ctx as cl:
        with ds_mod.DatasetWriter(out, n_frames=len(poses), cameras=cameras, metadata=metadata, key=key,
                                  depth=depth, parts=parts, chunk=chunk, overwrite=overwrite) as writer:
            if progress:
                ds_mod.report_start(writer)
            fill_parallel(writer, job, poses, cl, progress=progress)
            return writer.commit()
