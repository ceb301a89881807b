"""Scorer backends behind one protocol, and the registry that :class:`render.Scorer` and the CLI read.

A backend is built as ``cls(body, cameras, near=mm, far=mm, **options)`` with ``cameras`` already at
the scoring resolution, and implements :class:`ScorerBackend`: it takes validated pose hypotheses
(n, 40) and does its own forward kinematics (on the host with :mod:`render.kinematics`, or on the
device). Adding a backend = one module here and one :class:`BackendInfo` row in ``REGISTRY``; the
``--backend`` choices of every command and ``auto``'s candidates come from it.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ScorerBackend(Protocol):
    """What :class:`render.Scorer` needs from a backend (no branching on names)."""

    name: str
    nv: int  # views

    def set_observed(self, masks: np.ndarray) -> None:
        """The observed masks (Nv, H, W) bool at the scoring resolution."""

    def counts(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40), n >= 1 -> R, B, H pixel counts (n, Nv, 3) int64."""

    def silhouettes(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40), n >= 1 -> the model masks (n, Nv, H, W) bool as this backend draws them."""

    def release(self) -> None:
        """Free GL objects / worker processes; idempotent."""

    # optional: ``counts_grouped(Y, observations (K, Nv, H, W) bool, which (n,)) -> (n, Nv, 3)``, the
    # hypotheses of several observation sets in one call (see :func:`counts_grouped`)


def counts_grouped(backend, Y: np.ndarray, observations: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Counts (n, Nv, 3) of poses Y (n, 40), hypothesis i against observation set ``which[i]`` of
    ``observations`` (K, Nv, H, W) bool: in one call where the backend has ``counts_grouped`` (cpu, gl),
    else one ``set_observed`` + ``counts`` per set. Leaves the backend's observed masks undefined."""
    if hasattr(backend, "counts_grouped"):
        return backend.counts_grouped(Y, observations, which)
    out = np.zeros((len(Y), backend.nv, 3), np.int64)
    for k in np.unique(which):
        sel = which == k
        backend.set_observed(observations[k])
        out[sel] = backend.counts(Y[sel])
    return out


class HostKinematics:
    """Mixin for backends that draw from host-side skinning matrices (:mod:`render.kinematics`).

    The class defines ``counts_skinned(S)`` and ``render(S)`` on bone matrices (n, J, 3, 4) and
    sets ``self.skeleton``; this adds the pose-level :class:`ScorerBackend` methods.
    """

    skeleton = None

    def _skin(self, Y: np.ndarray) -> np.ndarray:
        from render.kinematics import skinning_matrices

        return skinning_matrices(Y, self.skeleton)

    def counts(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40) -> R, B, H pixel counts (n, Nv, 3) int64."""
        return self.counts_skinned(self._skin(Y))

    def silhouettes(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40) -> model masks (n, Nv, H, W) bool."""
        return self.render(self._skin(Y))


@dataclass(frozen=True)
class BackendInfo:
    """One registered backend: its name, where its class lives, a one-line summary, and whether
    ``auto`` measures it as a candidate."""

    name: str
    module: str
    cls: str
    summary: str
    auto_candidate: bool


REGISTRY: dict[str, BackendInfo] = {b.name: b for b in (
    BackendInfo("cpu", "render.backends.cpu", "CpuBackend",
                "numba rasteriser, parallel over hypotheses (fast on a CPU-only machine)", True),
    BackendInfo("gl", "render.backends.gl", "GlBackend",
                "OpenGL 4.5: forward kinematics, skinning and counting on the device (fast on a GPU)", True),
    BackendInfo("reference", "render.backends.reference", "ReferenceBackend",
                "pyrender, one render per hypothesis per view (the yardstick; slow)", False),
)}
NAMES: tuple[str, ...] = tuple(REGISTRY)
CHOICES: tuple[str, ...] = ("auto",) + NAMES  # what --backend accepts


def check_name(name: str, where: str = "backend") -> str:
    """``name`` if it is ``auto`` or a registered backend, else ValueError naming the choices."""
    if name not in CHOICES:
        raise ValueError(f"{where}: expected one of {', '.join(CHOICES)}, got {name!r}")
    return name


def backend_class(name: str) -> type:
    """The class of the registered backend ``name`` (imported on first use)."""
    info = REGISTRY.get(name)
    if info is None:
        raise ValueError(f"backend: expected one of {', '.join(NAMES)}, got {name!r}")
    return getattr(importlib.import_module(info.module), info.cls)
