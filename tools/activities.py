"""Several activities: the library behind `gidrmbo train --activity NAME=SRC,...` and the activity
measurements (true labels of a dataset, switch delays).

Each activity's sources are built-in scenes or trials (e.g. ``walk-train``, ``stand``) or motion files;
each activity is trained as :func:`tools.training.train_model` trains one model, and the models are
kept together in one :class:`estimator.activities.ActivityModel`.
"""
from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from estimator.activities import ActivityModel
from tools.training import train_model


def parse_activity(text: str) -> tuple[str, list[str]]:
    """'walk=walk-train,walk-train-2' -> ('walk', ['walk-train', 'walk-train-2'])."""
    name, sep, rest = str(text).partition("=")
    sources = [s for s in rest.split(",") if s]
    if not sep or not name or not sources or "/" in name:
        raise ValueError(f"--activity: expected NAME=SOURCE[,SOURCE...] (a scene, trial or motion file each), "
                         f"got {text!r}")
    return name, sources


def parse_transitions(text: str | None) -> list[tuple[str, str]] | None:
    """'walk-stand,stand-turn' -> [('walk', 'stand'), ('stand', 'turn')]; None -> None (every pair)."""
    if text is None:
        return None
    out = []
    for item in text.split(","):
        a, sep, b = item.partition(":")
        if not sep or not a or not b:
            raise ValueError(f"--transitions: expected A:B[,C:D...] pairs of activity names, got {text!r}")
        out.append((a, b))
    return out


def train_activities(sources: dict, transitions=None, progress: bool = False, **train_opts) -> ActivityModel:
    """One GIDRM per activity, ``sources`` = {name: [Motion, ...]}; ``train_opts`` go to
    :func:`tools.training.train_model` (fps, max_frames, max_iter, seed ...) for every activity."""
    if len(set(sources)) != len(sources) or not sources:
        raise ValueError("--activity: expected one or more activities with distinct names")
    models = {}
    for name, motions in tqdm(list(sources.items()), desc="activities", disable=not progress, unit="activity"):
        try:
            models[name] = train_model(motions, **train_opts)
        except ValueError as e:
            raise ValueError(f"--activity {name}: {e}") from None
    return ActivityModel(models, transitions)


def true_activities(dataset, start: int = 0, stop: int | None = None) -> list[str] | None:
    """The true activity of each frame of a dataset whose motion has activity segments (``gidrmbo generate
    --scene mixed``), frames [start, stop); None when it has none."""
    from scenes.activities import activity_labels

    labels = activity_labels(dataset.metadata.get("motion_meta", {}), dataset.n_frames)
    return None if labels is None else labels[start:stop]


def switch_delays(truth: list[str], believed: list[str]) -> list[dict]:
    """For every change of the true activity (frame t: truth[t] != truth[t - 1]): the frames until the
    believed activity first equals the new one (None if it never does before the next change)."""
    out = []
    changes = [t for t in range(1, len(truth)) if truth[t] != truth[t - 1]]
    for i, t in enumerate(changes):
        end = changes[i + 1] if i + 1 < len(changes) else len(truth)
        hit = next((u for u in range(t, end) if believed[u] == truth[t]), None)
        out.append({"frame": t, "to": truth[t], "delay": None if hit is None else hit - t})
    return out


def activity_accuracy(truth: list[str], believed: list[str]) -> float:
    """Share of frames whose believed activity is the true one."""
    return float(np.mean([a == b for a, b in zip(truth, believed)]))
