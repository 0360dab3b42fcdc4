"""Map files: a rectangular border and axis-aligned rectangular obstacles (the planner, the simulator, the camera and the recorder share them).

A map file (``deploy/maps/*.toml``) is a TOML table with the border
``x_min_m, x_max_m, y_min_m, y_max_m`` and an array ``[[obstacles]]`` of named
rectangles with the same four keys, all in metres in the world frame W
(docs/thesis.md §2). Obstacles are closed rectangles inside the border.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from shared.arena import Arena, Rect
from shared.config import from_dict, read_toml
from shared.models import Models


@dataclass(frozen=True)
class Obstacle:
    name: str
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def validate(self) -> None:
        if not self.x_max_m > self.x_min_m:
            raise ValueError(f"obstacle {self.name!r}: x_max_m ({self.x_max_m}) must exceed x_min_m ({self.x_min_m})")
        if not self.y_max_m > self.y_min_m:
            raise ValueError(f"obstacle {self.name!r}: y_max_m ({self.y_max_m}) must exceed y_min_m ({self.y_min_m})")


@dataclass(frozen=True)
class WorldMap:
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    name: str = ""
    obstacles: tuple[Obstacle, ...] = ()

    def validate(self) -> None:
        if not (self.x_max_m > self.x_min_m and self.y_max_m > self.y_min_m):
            raise ValueError(f"the border needs x_max_m > x_min_m and y_max_m > y_min_m, got "
                             f"x ∈ [{self.x_min_m}, {self.x_max_m}], y ∈ [{self.y_min_m}, {self.y_max_m}]")
        names = [o.name for o in self.obstacles]
        for name in names:
            if names.count(name) > 1:
                raise ValueError(f"obstacle name {name!r} is used twice")
        for o in self.obstacles:
            if o.x_min_m < self.x_min_m or o.x_max_m > self.x_max_m or o.y_min_m < self.y_min_m \
                    or o.y_max_m > self.y_max_m:
                raise ValueError(f"obstacle {o.name!r} extends outside the border")

    def contains(self, x_m: float, y_m: float) -> bool:
        """True when the point is inside the border (closed)."""
        return self.x_min_m <= x_m <= self.x_max_m and self.y_min_m <= y_m <= self.y_max_m

    def describe(self) -> str:
        return (f"map {self.name or '(unnamed)'} x ∈ [{self.x_min_m:g}, {self.x_max_m:g}] m, "
                f"y ∈ [{self.y_min_m:g}, {self.y_max_m:g}] m")

    def arena(self) -> Arena:
        """The same map as the simulator's and recorder's :class:`shared.arena.Arena`."""
        return Arena(Rect(self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m, "border"),
                     tuple(Rect(o.x_min_m, o.x_max_m, o.y_min_m, o.y_max_m, o.name) for o in self.obstacles))


def load_map(path: str | Path) -> WorldMap:
    """Read and validate a map file; errors are ConfigError naming the file and the key."""
    path = Path(path)
    return from_dict(WorldMap, read_toml(path), f"{path}:")


def floor_area(models: Models) -> Arena:
    """The floor grid's area with no obstacles (the localization map, docs/thesis.md §4.1)."""
    f = models.floor
    return Arena(Rect(f.x_min_m, f.x_max_m, f.y_min_m, f.y_max_m, "border"))


def load_for(map_file: str, models: Models) -> Arena:
    """The arena of a planner map file, or the floor area when ``map_file`` is empty."""
    if not map_file:
        return floor_area(models)
    return load_map(map_file).arena()
