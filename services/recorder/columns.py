"""Rows gathered per entity and sent to Rerun as columns.

A ``rec.log`` call costs ~50-130 µs; ``rec.send_columns`` costs 2-16 µs a row
(measured on rerun-sdk 0.41). The recorder draws every pose, number and
command at its full rate, so it gathers them here and sends each entity's rows
at once on every flush (a fraction of a second of stamps).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rerun as rr


class Columns:
    """One entity's rows: ``build(rows)`` turns them into the archetype's columns at the flush."""

    def __init__(self, entity: str, build: Callable[[Sequence[Any]], Any]):
        self.entity, self.build = entity, build
        self.times: list[float] = []
        self.rows: list[Any] = []

    def add(self, stamp_ns: int, row: Any) -> None:
        self.times.append(stamp_ns * 1e-9)
        self.rows.append(row)

    def flush(self, rec: rr.RecordingStream) -> int:
        """Send the gathered rows; the number sent."""
        if not self.rows:
            return 0
        rec.send_columns(self.entity, indexes=[rr.TimeColumn("stamp", timestamp=np.array(self.times))],
                         columns=self.build(self.rows))
        n = len(self.rows)
        self.times, self.rows = [], []
        return n


class Series(Columns):
    """Named numbers as the series of one entity (a ``Scalars`` row of all of them).

    A name keeps its series index for the whole run (new names are appended, a
    name absent from a row is NaN there), so history never changes label.
    """

    def __init__(self, entity: str):
        super().__init__(entity, self._scalars)
        self.names: list[str] = []
        self._labelled = 0

    def add(self, stamp_ns: int, row: dict[str, float]) -> None:
        self.names.extend(k for k in row if k not in self.names)
        super().add(stamp_ns, row)

    def flush(self, rec: rr.RecordingStream) -> int:
        if self.rows and len(self.names) != self._labelled:
            rec.log(self.entity, rr.SeriesLines(names=list(self.names)), static=True)
            self._labelled = len(self.names)
        return super().flush(rec)

    def _scalars(self, rows: Sequence[dict[str, float]]):
        values = np.array([[row.get(k, math.nan) for k in self.names] for row in rows], float)
        return rr.Scalars.columns(scalars=values)


def strips(rows: Sequence[np.ndarray]):
    """One line strip per row, all of the same number of points (one array: Rerun's fast path)."""
    return rr.LineStrips2D.columns(strips=np.stack(rows)).partition([1] * len(rows))


def strip_sets(rows: Sequence[np.ndarray]):
    """Any number of line strips per row: each row a (k, points, 2) array, the same points for all."""
    flat = np.concatenate([np.asarray(r, float) for r in rows])
    return rr.LineStrips2D.columns(strips=flat).partition([len(row) for row in rows])


def point_sets(rows: Sequence[np.ndarray]):
    """Any number of points per row (none: nothing drawn at that stamp)."""
    flat = np.concatenate([np.asarray(r, float).reshape(-1, 2) for r in rows])
    return rr.Points2D.columns(positions=flat).partition([len(r) for r in rows])


def images(rows: Sequence[tuple[bytes, str]]):
    """One encoded image (bytes, media type) per row."""
    return rr.EncodedImage.columns(blob=[b for b, _ in rows], media_type=[m for _, m in rows])


def texts(rows: Sequence[str]):
    return rr.TextLog.columns(text=list(rows))
