"""3-D latent-space figures of a fitted GIDRM (the paper's Figs. 2 and 3a/b), matplotlib Agg.

Training latents (the ring) as filled blue dots joined in time order; frames projected through the
back-mapping g as hollow green circles.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from scenes import atomic  # noqa: E402


def _ring(ax, X, lengths):
    start = 0
    for n in lengths:
        seg = X[start:start + n]
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], "-", color="tab:blue", lw=0.8, alpha=0.6)
        start += n
    ax.scatter(X[:, 0], X[:, 1], X[:, 2], s=10, c="tab:blue", depthshade=False, label=f"training latents ({len(X)})")
    ax.scatter(*X[0], s=60, marker="^", c="k", depthshade=False, label="first frame")


def plot_latent(model, out, project=None, title: str | None = None, dpi: int = 110) -> Path:
    """Write a PNG with the root and pose latent spaces side by side.

    ``model``: fitted :class:`estimator.gidrm.GIDRM`; ``project``: optional poses (m, 40) mapped through g
    and drawn as hollow circles. Returns the written path (atomic replace).
    """
    out = Path(out)
    proj = model.transform(project) if project is not None and len(project) else None
    fig = plt.figure(figsize=(12, 5.6))
    for k, (name, sub) in enumerate((("root (position + orientation)", model.root_),
                                     ("pose (34 joint angles)", model.pose_))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        _ring(ax, sub.X_, sub.lengths_)
        if proj is not None:
            P = proj[k]
            ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=22, facecolors="none", edgecolors="tab:green",
                       linewidths=0.9, depthshade=False, label=f"projected through g ({len(P)})")
        ax.set_title(f"{name}: N={len(sub.X_)}, N_k={sub.backmap_.n_centres_}")
        ax.set_xlabel("x1")
        ax.set_ylabel("x2")
        ax.set_zlabel("x3")
        ax.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic.atomic_file(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    return out
