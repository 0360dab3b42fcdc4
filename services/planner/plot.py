"""A plan drawn like the thesis's figures 4.8–4.11: the map and its obstacles,
the humanoid's path dotted, Karel's dashed, start and goal marked."""

from __future__ import annotations

from pathlib import Path

try:
    import matplotlib
except ImportError as exc:   # plotting is an optional extra: no robot process needs it
    raise ImportError("plotting needs matplotlib: pip install -e '.[plots]'") from exc

matplotlib.use("Agg")
import matplotlib.patches as patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

from services.planner.result import PlanResult  # noqa: E402
from shared.maps import WorldMap  # noqa: E402


def plot_plan(world: WorldMap, plan: PlanResult, path: str | Path, title: str = "") -> None:
    """Write the figure to ``path`` (PNG, or any format matplotlib infers from the suffix)."""
    fig, ax = plt.subplots(figsize=(7.5, 7.0))
    ax.add_patch(patches.Rectangle((world.x_min_m, world.y_min_m), world.x_max_m - world.x_min_m,
                                   world.y_max_m - world.y_min_m, fill=False, edgecolor="black"))
    for o in world.obstacles:
        ax.add_patch(patches.Rectangle((o.x_min_m, o.y_min_m), o.x_max_m - o.x_min_m, o.y_max_m - o.y_min_m,
                                       facecolor="0.6", edgecolor="black"))
        ax.text((o.x_min_m + o.x_max_m) / 2, (o.y_min_m + o.y_max_m) / 2, o.name, ha="center", va="center")
    humanoid = [plan.humanoid_start] + [s.humanoid for s in plan.steps]
    karel = [plan.karel_start] + [s.karel for s in plan.steps]
    ax.plot([p.x_m for p in humanoid], [p.y_m for p in humanoid], ":", color="tab:blue", linewidth=2,
            label="humanoid")
    ax.plot([p.x_m for p in karel], [p.y_m for p in karel], "--", color="tab:red", linewidth=1.5, label="Karel")
    ax.plot(plan.humanoid_start.x_m, plan.humanoid_start.y_m, "o", color="tab:blue", label="humanoid start")
    ax.plot(plan.karel_start.x_m, plan.karel_start.y_m, "s", color="tab:red", label="Karel start")
    ax.plot(plan.humanoid_goal.x_m, plan.humanoid_goal.y_m, "*", color="tab:green", markersize=14, label="goal")
    ax.set_xlim(world.x_min_m, world.x_max_m)
    ax.set_ylim(world.y_min_m, world.y_max_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    status = f"cost {plan.cost:.3f}" if plan.ok else f"no path: {plan.reason}"
    ax.set_title(f"{title}\n{status}" if title else status, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
