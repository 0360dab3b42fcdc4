"""Figures and tables of the experiments (matplotlib, Agg backend)."""

from __future__ import annotations

import json
from pathlib import Path

try:
    import matplotlib
except ImportError as exc:   # plotting is an optional extra: no robot process needs it
    raise ImportError("plotting needs matplotlib: pip install -e '.[plots]'") from exc

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {"truth": "#2ca02c", "ekf": "#1f77b4", "kf": "#1f77b4", "geometric": "#ff7f0e", "odometry": "#d62728"}


def axes_map(ax, floor=None, arena=None) -> None:
    if floor is not None:
        for beta, c in floor.lines():
            if beta == 0.0:
                ax.plot([c, c], [floor.y_min_m, floor.y_max_m], color="#dddddd", lw=0.8, zorder=0)
            else:
                ax.plot([floor.x_min_m, floor.x_max_m], [c, c], color="#dddddd", lw=0.8, zorder=0)
    if arena is not None:
        b = arena.border
        ax.plot([b.x0, b.x1, b.x1, b.x0, b.x0], [b.y0, b.y0, b.y1, b.y1, b.y0], color="k", lw=1)
        for o in arena.obstacles:
            ax.add_patch(plt.Rectangle((o.x0, o.y0), o.x1 - o.x0, o.y1 - o.y0, color="#555555"))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def paths_figure(path: Path, title: str, series: dict[str, np.ndarray], floor=None, arena=None,
                 zone: tuple[float, float, float] | None = None, styles: dict[str, str] | None = None,
                 limits: tuple | None = None) -> None:
    fig, ax = plt.subplots(figsize=(8, 5.8))
    axes_map(ax, floor, arena)
    if limits is not None:
        ax.set_xlim(limits[0][0], limits[1][0])
        ax.set_ylim(limits[0][1], limits[1][1])
    if zone is not None:
        ax.add_patch(plt.Circle(zone[:2], zone[2], color="#ffbb78", alpha=0.4, label="disturbance zone"))
    for name, xy in series.items():
        ax.plot(xy[:, 0], xy[:, 1], (styles or {}).get(name, "-"), color=COLOURS.get(name.split()[0]), lw=1.3, label=name)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    save(fig, path)


def error_figure(path: Path, title: str, x: np.ndarray, errors: dict[str, np.ndarray], xlabel: str = "time (s)",
                 shade: np.ndarray | None = None, ylabel: str = "position error (m)", log: bool = False) -> None:
    fig, ax = plt.subplots(figsize=(8, 3.6))
    if shade is not None and shade.any():
        ax.fill_between(x, 0, 1, where=shade, color="#ffbb78", alpha=0.4, transform=ax.get_xaxis_transform(),
                        label="in the disturbance zone")
    for name, e in errors.items():
        ax.plot(x, e, color=COLOURS.get(name), lw=1.1, label=name)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    save(fig, path)


def write_tables(out: Path, name: str, header: list[str], rows: list[list], data: dict, notes: list[str]) -> None:
    """``<name>.md`` (a Markdown table and notes) and ``<name>.json`` (everything)."""
    def cell(v) -> str:
        if v is None:
            return "–"
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    (out / f"{name}.md").write_text("\n".join(lines + [""] + notes) + "\n")
    (out / f"{name}.json").write_text(json.dumps(data, indent=2))
