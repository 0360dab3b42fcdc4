"""tandem marker --out FILE.pdf|.png: the rhombus marker to print at its exact size, and the floor-grid tape layout.

The marker page is drawn 1:1 on an A4 sheet: the light patch with a cutting
outline, the dark rhombus of ``[model.marker]`` at its centre and a 10 cm scale
bar to check the print (print at 100 %, no "fit to page"). The floor page is a
scaled drawing of the tape layout of ``[model.floor]``: every line, its
position and the tape width. A PDF holds both pages; a PNG is the marker page,
with the floor drawing beside it as ``<name>-floor.png``.

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

from pathlib import Path

from shared.cliparse import Parser
from shared.errors import ConfigError
from shared.models import FloorGrid, MarkerModel
from shared.runtime import Deployment

A4_M = (0.210, 0.297)
INCH_M = 0.0254
SCALE_BAR_M = 0.10
GREY = {"patch": "#ececec", "rhombus": "#161616"}       # as the simulated camera renders them (scene.py)


def marker_page(marker: MarkerModel):
    """A figure of an A4 page whose data units are metres on paper (1:1)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    w, h = A4_M
    fig = plt.figure(figsize=(w / INCH_M, h / INCH_M))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_axis_off()
    cx, cy = w / 2, h / 2 + 0.03
    pw, ph = marker.patch_width_m, marker.patch_height_m
    ax.add_patch(Rectangle((cx - pw / 2, cy - ph / 2), pw, ph, facecolor=GREY["patch"], edgecolor="black",
                           linewidth=0.3, linestyle=(0, (4, 4))))
    dh, dv = marker.diag_h_m / 2, marker.diag_v_m / 2
    ax.add_patch(Polygon([(cx, cy + dv), (cx + dh, cy), (cx, cy - dv), (cx - dh, cy)], closed=True,
                         facecolor=GREY["rhombus"], edgecolor="none"))
    x0, y0 = cx - SCALE_BAR_M / 2, cy - ph / 2 - 0.03
    ax.plot([x0, x0 + SCALE_BAR_M], [y0, y0], color="black", linewidth=1.0)
    for i in range(11):
        tick = 0.004 if i % 5 else 0.007
        ax.plot([x0 + i * SCALE_BAR_M / 10] * 2, [y0, y0 + tick], color="black", linewidth=0.6)
    ax.text(cx, y0 - 0.008, "10 cm: measure this bar; print at 100 % (no fit to page)", ha="center", va="top",
            fontsize=8)
    ax.text(cx, 0.02, f"tandem marker: rhombus diagonals {100 * marker.diag_h_m:.1f} cm (across) x "
                      f"{100 * marker.diag_v_m:.1f} cm (up); light patch {100 * pw:.1f} x {100 * ph:.1f} cm, cut "
                      f"on the dashed line; its centre {100 * marker.centre_height_m:.1f} cm above the floor",
            ha="center", va="bottom", fontsize=6.5, wrap=True)
    return fig


def floor_page(floor: FloorGrid):
    """A scaled drawing of the floor's tape lines (landscape A4)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(A4_M[1] / INCH_M, A4_M[0] / INCH_M))
    ax = fig.add_axes((0.08, 0.12, 0.88, 0.76))
    for beta, c in floor.lines():
        if beta == 0.0:
            ax.plot([c, c], [floor.y_min_m, floor.y_max_m], color="black", linewidth=1.2)
            ax.text(c, floor.y_min_m - 0.15, f"x = {c:g} m", ha="center", va="top", fontsize=7)
        else:
            ax.plot([floor.x_min_m, floor.x_max_m], [c, c], color="black", linewidth=1.2)
            ax.text(floor.x_min_m - 0.1, c, f"y = {c:g} m", ha="right", va="center", fontsize=7)
    ax.set_xlim(floor.x_min_m - 0.6, floor.x_max_m + 0.3)
    ax.set_ylim(floor.y_min_m - 0.6, floor.y_max_m + 0.3)
    ax.set_aspect("equal")
    ax.set_axis_off()
    n = len(floor.lines())
    ax.set_title(f"floor grid: {n} tape lines every {floor.spacing_m:g} m over {floor.x_max_m - floor.x_min_m:g} x "
                 f"{floor.y_max_m - floor.y_min_m:g} m, tape {100 * floor.line_width_m:.1f} cm wide, dark on a "
                 f"light floor; lay each line's centre on its mark, square to within 1°", fontsize=8)
    return fig


def write(out: Path, marker: MarkerModel, floor: FloorGrid, dpi: int = 300) -> list[Path]:
    """The pages into ``out`` (.pdf: both; .png: the marker, and the floor as ``<stem>-floor.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    pages = [marker_page(marker), floor_page(floor)]
    try:
        if out.suffix.lower() == ".pdf":
            with PdfPages(out) as pdf:
                for fig in pages:
                    pdf.savefig(fig)
            return [out]
        floor_out = out.with_name(f"{out.stem}-floor{out.suffix}")
        pages[0].savefig(out, dpi=dpi)
        pages[1].savefig(floor_out, dpi=dpi)
        return [out, floor_out]
    finally:
        for fig in pages:
            plt.close(fig)


def build_parser() -> Parser:
    p = Parser(prog="tandem marker", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="FILE.pdf (both pages) or FILE.png (the marker; the floor beside it)")
    p.add_argument("--deploy", default="deploy/hardware.toml", help="deploy file: [model.marker] and [model.floor]")
    p.add_argument("--dpi", type=int, default=300, help="resolution of a PNG (the marker stays at its size)")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.suffix.lower() not in (".pdf", ".png"):
        raise ConfigError(f"{out}: write a .pdf or a .png")
    if not out.parent.is_dir():
        raise ConfigError(f"{out.parent}: no such folder")
    try:
        import matplotlib  # noqa: F401
    except ModuleNotFoundError:
        raise ConfigError("tandem marker draws with matplotlib: pip install -e '.[plots]'") from None
    model = Deployment.load(args.deploy).model
    for path in write(out, model.marker, model.floor, args.dpi):
        print(path.resolve())
    return 0
