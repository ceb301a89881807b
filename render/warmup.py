"""Ahead-of-time warm-up of the scorer: ``python -m render.warmup`` (``tools/setup.sh`` runs it).

A fresh checkout has no numba cache, so the first ``gidrmbo estimate`` would spend seconds
compiling kernels on its first frame. This compiles every kernel of the scoring hot path once, by
running the real code path on a small problem -- host forward kinematics (serial and parallel
variants) and the ``cpu`` backend's counting (one thread and the parallel blocks) and rendering
kernels -- so numba writes its cache (``cache=True``: ``__pycache__`` next to the sources, or
numba's user cache where those are read-only). Then ``auto``'s per-machine measurement is taken
and cached (:mod:`render.backends.auto`), unless ``--no-auto``; ``--refresh-auto`` measures again.
"""
from __future__ import annotations

import argparse
import sys
import time


def compile_kernels() -> float:
    """Run every numba kernel of the scorer once with the argument types the scorer uses; seconds taken."""
    from render.backends.auto import workload
    from render.backends.cpu import CpuBackend
    from render.kinematics import PARALLEL_FROM, skinning_matrices

    t0 = time.perf_counter()
    body, cams, truth, Y = workload(max(PARALLEL_FROM, 64))
    skinning_matrices(Y[:1], body.skeleton)  # serial kernel
    skinning_matrices(Y, body.skeleton)  # parallel kernel (main thread, >= PARALLEL_FROM poses)
    be = CpuBackend(body, [c.scaled(160, 120) for c in cams])
    be.set_observed(be.silhouettes(truth[None])[0])  # rendering kernel
    be.counts(Y[:1])  # one-thread counting
    be.counts(Y)  # parallel blocks
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m render.warmup", description=__doc__.splitlines()[0])
    p.add_argument("--no-auto", action="store_true", help="do not measure and cache the auto backend choice")
    p.add_argument("--refresh-auto", action="store_true",
                   help="measure the auto backend choice again even when this machine's cached one is current")
    args = p.parse_args(argv)
    print(f"compiled the scorer's kernels in {compile_kernels():.1f} s")
    if not args.no_auto:
        from render.backends.auto import cache_path, choose

        try:
            c = choose(refresh=args.refresh_auto)
        except RuntimeError as exc:
            print(f"auto backend: not measured ({exc})", file=sys.stderr)
            return 0
        rates = ", ".join(f"{k} {v:,.0f} hyp/s" for k, v in c["rates"].items())
        how = "cached earlier" if c["cached"] else "measured now"
        print(f"auto backend on this machine: {c['backend']} ({rates}, {how}; in {cache_path()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
