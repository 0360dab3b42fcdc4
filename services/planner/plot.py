"""A plan drawn like the thesis's figures 4.8–4.11: the map and its obstacles,
the humanoid's path dotted, Karel's dashed, start and goal marked; small arrows
give both robots' headings along the way, and a few shaded sectors Karel's
camera field of view (the band D_min–D_max within ±α_cam_max of its heading)."""

from __future__ import annotations

import math
from pathlib import Path

try:
    import matplotlib
except ImportError as exc:   # plotting is an optional extra: no robot process needs it
    raise ImportError("plotting needs matplotlib: pip install -e '.[plots]'") from exc

matplotlib.use("Agg")
import matplotlib.patches as patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

from services.planner.params import PlannerParams  # noqa: E402
from services.planner.result import PlanResult  # noqa: E402
from services.planner.scenario import Pose  # noqa: E402
from shared.maps import WorldMap  # noqa: E402

ARROWS = 30            # about this many heading arrows per robot along the plan
CONES = 6              # and this many of Karel's fields of view (start and end included)


def evenly(n_items: int, count: int) -> list[int]:
    """About ``count`` indices spread evenly over range(n_items), the first and last included."""
    if n_items <= count:
        return list(range(n_items))
    return sorted({round(k * (n_items - 1) / (count - 1)) for k in range(count)})


def plot_plan(world: WorldMap, plan: PlanResult, path: str | Path, title: str = "",
              params: PlannerParams | None = None) -> None:
    """Write the figure to ``path`` (PNG, or any format matplotlib infers from the suffix).

    ``params`` give the camera's geometry for the field-of-view sectors (the defaults when None).
    """
    p = params or PlannerParams()
    fig, ax = plt.subplots(figsize=(7.5, 7.0))
    draw_map(ax, world)
    humanoid = [plan.humanoid_start] + [s.humanoid for s in plan.steps]
    karel = [plan.karel_start] + [s.karel for s in plan.steps]
    for k, i in enumerate(evenly(len(karel), CONES) if plan.ok else []):
        _camera_cone(ax, karel[i], p, label="Karel's field of view" if k == 0 else None)
    ax.plot([q.x_m for q in humanoid], [q.y_m for q in humanoid], ":", color="tab:blue", linewidth=2,
            label="humanoid")
    ax.plot([q.x_m for q in karel], [q.y_m for q in karel], "--", color="tab:red", linewidth=1.5, label="Karel")
    for poses, colour in ((humanoid, "tab:blue"), (karel, "tab:red")):
        shown = [poses[i] for i in evenly(len(poses), ARROWS)]
        ax.quiver([q.x_m for q in shown], [q.y_m for q in shown],
                  [math.cos(math.radians(q.theta_deg)) for q in shown],
                  [math.sin(math.radians(q.theta_deg)) for q in shown],
                  color=colour, angles="xy", scale_units="inches", scale=4.0, width=0.004, headwidth=4,
                  headlength=4, zorder=3)
    ax.plot(plan.humanoid_start.x_m, plan.humanoid_start.y_m, "o", color="tab:blue", label="humanoid start")
    ax.plot(plan.karel_start.x_m, plan.karel_start.y_m, "s", color="tab:red", label="Karel start")
    ax.plot(plan.humanoid_goal.x_m, plan.humanoid_goal.y_m, "*", color="tab:green", markersize=14, label="goal")
    status = f"cost {plan.cost:.3f}" if plan.ok else f"no path: {plan.reason}"
    ax.set_title(f"{title}\n{status}; arrows: headings" if title else status, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_map(ax, world: WorldMap) -> None:
    """The map's border and its named obstacles, in metres, on equal axes."""
    ax.add_patch(patches.Rectangle((world.x_min_m, world.y_min_m), world.x_max_m - world.x_min_m,
                                   world.y_max_m - world.y_min_m, fill=False, edgecolor="black"))
    for o in world.obstacles:
        ax.add_patch(patches.Rectangle((o.x_min_m, o.y_min_m), o.x_max_m - o.x_min_m, o.y_max_m - o.y_min_m,
                                       facecolor="0.6", edgecolor="black"))
        ax.text((o.x_min_m + o.x_max_m) / 2, (o.y_min_m + o.y_max_m) / 2, o.name, ha="center", va="center")
    ax.set_xlim(world.x_min_m, world.x_max_m)
    ax.set_ylim(world.y_min_m, world.y_max_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _camera_cone(ax, karel: Pose, p: PlannerParams, label: str | None) -> None:
    """Karel's camera field of view at a pose: the sector D_min–D_max within ±α_cam_max of the heading."""
    theta = math.radians(karel.theta_deg)
    cx, cy = karel.x_m + p.camera_offset_m * math.cos(theta), karel.y_m + p.camera_offset_m * math.sin(theta)
    ax.add_patch(patches.Wedge((cx, cy), p.d_max_m, karel.theta_deg - p.cam_fov_max_deg,
                               karel.theta_deg + p.cam_fov_max_deg, width=p.d_max_m - p.d_min_m,
                               facecolor="tab:orange", alpha=0.25, edgecolor="tab:orange", linewidth=1.0,
                               label=label, zorder=1))
