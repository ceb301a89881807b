"""How it is rendered: EGL off-screen context, silhouettes/depth/part masks, the projection scorer."""


def __getattr__(name):
    """Lazy ``render.Scorer`` (importing :mod:`render` stays cheap: no numba, no GL)."""
    if name == "Scorer":
        from render.scorer import Scorer

        return Scorer
    raise AttributeError(f"module 'render' has no attribute {name!r}")
