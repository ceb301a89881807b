"""Several trackers on one scorer, their hypotheses counted together: batches large enough to fill a GPU.

A tracker asks for a few dozen scores at a time (a linear search, a Boltzmann round, the fine-tuning
samples); one call per request leaves a GPU mostly idle. :class:`SharedScorer` lets K trackers that step
side by side (each in its own thread, on its own frames: other seeds, trials or datasets with the same
cameras) share one :class:`render.Scorer`: every member's requests wait until each live member has one
pending, then all of them go to the backend in **one** call, each hypothesis counted against its own
member's silhouettes (``counts_grouped`` of the backends; the observation sets differ per member).
Counting does not depend on the batch, so every member gets exactly the scores it would get alone,
and its track is the same bit for bit.

Only the serving thread (the one that calls :meth:`SharedScorer.run`) touches the backend, so a GL
context stays on the thread that made it. Each member sees a :class:`ScorerView`, which has the part of
the :class:`render.Scorer` interface that trackers use (``observe``, ``valid``, ``score``, ``counts``,
``body``, ``cameras``, ``resolution``, ``backend_name``).
"""
from __future__ import annotations

import threading
import time

import numpy as np

from render import backends as _backends
from render import objective as _objective
from render.scorer import observed_masks
from scenes import layout


class ScorerView:
    """One member's face of a :class:`SharedScorer`: its own observed silhouettes, the shared backend."""

    def __init__(self, shared: "SharedScorer"):
        self._shared = shared
        sc = shared.scorer
        self.body, self.cameras, self.resolution = sc.body, sc.cameras, sc.resolution
        self.S, self.alpha, self.backend_name = sc.S, sc.alpha, sc.backend_name
        w, h = self.resolution
        self.masks = np.zeros((len(self.cameras), h, w), bool)
        self.valid = np.zeros(len(self.cameras), bool)
        # seconds this member spent waiting for shared calls, and its share of those calls' time (by its
        # hypotheses): its own time is wall time - waited_s + shared_s
        self.waited_s = self.shared_s = 0.0

    @property
    def own_seconds_offset(self) -> float:
        """What to add to this member's wall-clock time to get its own: its share of the shared calls
        minus the time it waited for them (which includes the other members' work)."""
        return self.shared_s - self.waited_s

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def observe(self, silhouettes) -> None:
        """As :meth:`render.Scorer.observe`, for this member only."""
        self.masks, self.valid = observed_masks(silhouettes, self.cameras, self.resolution)

    def counts(self, Y) -> np.ndarray:
        """R, B, H counts (n, Nv, 3), gathered with the other members' requests into one backend call."""
        Y = layout.validate_poses(Y, "hypotheses")
        if len(Y) == 0:
            return np.zeros((0, self.n_views, 3), np.int64)
        return self._shared._request(self, Y)

    def score(self, Y) -> np.ndarray:
        """F (eq. 1) per hypothesis, as :meth:`render.Scorer.score`."""
        if not self.valid.any():
            raise ValueError("observations: no camera has a non-empty silhouette; call observe() with at least one")
        return _objective.objective(self.counts(Y), self.valid, self.S, self.alpha)


class SharedScorer:
    """One :class:`render.Scorer` shared by trackers that run side by side in threads (module docstring).

    ``calls`` and ``hypotheses`` count the backend calls made and the hypotheses they held (the mean batch
    is their ratio)."""

    def __init__(self, scorer):
        self.scorer = scorer
        self._cv = threading.Condition()
        self._pending: list[dict] = []
        self._active = 0
        self._closed: BaseException | None = None  # set when the serving thread stops early
        self.calls = self.hypotheses = 0

    def _request(self, view: ScorerView, Y: np.ndarray) -> np.ndarray:
        slot = {"view": view, "masks": view.masks, "Y": Y, "done": False, "result": None, "error": None}
        t0 = time.perf_counter()
        with self._cv:
            if self._closed is not None:
                raise RuntimeError("side by side: the serving thread has stopped") from self._closed
            self._pending.append(slot)
            self._cv.notify_all()
            while not slot["done"]:
                self._cv.wait()
        view.waited_s += time.perf_counter() - t0
        if slot["error"] is not None:
            raise slot["error"]
        return slot["result"]

    def _flush(self) -> None:
        """Count every pending request in one backend call (the serving thread, lock held)."""
        batch, self._pending = self._pending, []
        sets, index = [], {}
        for s in batch:  # one observation set per distinct mask array (a member's current frame)
            key = id(s["masks"])
            if key not in index:
                index[key] = len(sets)
                sets.append(s["masks"])
        which = np.concatenate([np.full(len(s["Y"]), index[id(s["masks"])], np.int64) for s in batch])
        Y = np.concatenate([s["Y"] for s in batch])
        t0 = time.perf_counter()
        try:
            counts = _backends.counts_grouped(self.scorer.backend, Y, np.stack(sets), which)
            self.calls += 1
            self.hypotheses += len(Y)
            a = 0
            for s in batch:
                s["result"], a = counts[a:a + len(s["Y"])], a + len(s["Y"])
        except Exception as e:  # every member of the batch raises it
            for s in batch:
                s["error"] = e
        finally:  # (a KeyboardInterrupt too: the members are released before it goes on)
            dt = time.perf_counter() - t0
            for s in batch:
                s["view"].shared_s += dt * len(s["Y"]) / max(1, len(Y))
                if s["result"] is None and s["error"] is None:
                    s["error"] = RuntimeError("side by side: the shared call was interrupted")
                s["done"] = True
            self._cv.notify_all()

    def run(self, jobs: list) -> list:
        """Run ``jobs`` (callables taking a :class:`ScorerView`) side by side, each in its own thread, serving
        their score requests from this thread; returns their results in order. A job that raises stops
        only itself; the first error is raised once every job has ended."""
        results, errors = [None] * len(jobs), [None] * len(jobs)
        views = [ScorerView(self) for _ in jobs]

        def member(i):
            try:
                results[i] = jobs[i](views[i])
            except BaseException as e:  # noqa: BLE001 (re-raised below, in the serving thread)
                errors[i] = e
            finally:
                with self._cv:
                    self._active -= 1
                    self._cv.notify_all()

        threads = [threading.Thread(target=member, args=(i,), daemon=True, name=f"gidrmbo-member-{i}")
                   for i in range(len(jobs))]
        self._closed = None
        started = []
        try:
            for t in threads:
                with self._cv:
                    self._active += 1
                try:
                    t.start()
                except BaseException:
                    with self._cv:
                        self._active -= 1
                    raise
                started.append(t)
            with self._cv:
                while self._active > 0 or self._pending:
                    if self._pending and len(self._pending) >= self._active:
                        self._flush()
                    else:
                        self._cv.wait()
        except BaseException as e:  # stop serving: release every waiting member with an error, then join
            with self._cv:
                self._closed = e
                for s in self._pending:
                    s["error"], s["done"] = RuntimeError("side by side: the serving thread has stopped"), True
                self._pending = []
                self._cv.notify_all()
            raise
        finally:
            for t in started:
                t.join()
        first = next((e for e in errors if e is not None), None)
        if first is not None:
            raise first
        return results


def run_side_by_side(scorer, jobs: list) -> tuple[list, dict]:
    """``jobs`` (callables taking a scorer) run side by side on ``scorer``, their hypotheses counted together:
    (results in order, {"calls", "hypotheses", "mean_batch"})."""
    shared = SharedScorer(scorer)
    results = shared.run(jobs)
    return results, {"calls": shared.calls, "hypotheses": shared.hypotheses,
                     "mean_batch": shared.hypotheses / max(1, shared.calls)}


__all__ = ["SharedScorer", "ScorerView", "run_side_by_side"]
