"""The behaviour-grid heatmap (the paper's Fig. 3 style), drawn one way for the run directory's pictures
(`evolve.plots`) and the library report (`library.report`): normalised fitness in viridis, a legend for
the cells that hold no walking gait, and axes wide enough for every gait's own descriptors.

Why the last: pyribs files a gait whose turn rate or speed lies beyond the grid's box into the edge cell,
so a library's primitives reach past the grid (the shipped one spans -1.28 .. +1.45 rad/s on a ±1 grid).
Plotting only the box hid that; the dots and the dashed box show it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.image import AxesImage

EMPTY_COLOUR = "#eeeeee"
FALLEN_COLOUR = "#d6604d"


def draw_fitness_grid(ax: Axes, grid: np.ndarray, x_range: tuple[float, float], y_range: tuple[float, float], *,
                      fallen: np.ndarray | None = None, points: np.ndarray | None = None) -> AxesImage:
    """Draw on a matplotlib `ax` and return the image (for a colour bar).

    grid (n_turn, n_speed): normalised fitness, NaN where no walking gait is. fallen (same shape, bool):
    cells whose elite fell, shown in their own colour. points (n, 2): each gait's (turn rate, speed)."""
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch, Rectangle

    (x0, x1), (y0, y1) = (float(v) for v in x_range), (float(v) for v in y_range)
    extent = (x0, x1, y0, y1)
    cmap = colormaps["viridis"].with_extremes(bad=EMPTY_COLOUR)
    im = ax.imshow(np.ma.masked_invalid(np.asarray(grid, dtype=np.float64).T), origin="lower", aspect="auto",
                   cmap=cmap, vmin=0.0, vmax=1.0, extent=extent, interpolation="nearest")
    handles = [Patch(facecolor=EMPTY_COLOUR, edgecolor="0.6", label="empty")]
    if fallen is not None and np.any(fallen):
        overlay = np.ma.masked_invalid(np.where(np.asarray(fallen, dtype=bool).T, 1.0, np.nan))
        ax.imshow(overlay, origin="lower", aspect="auto", cmap=ListedColormap([FALLEN_COLOUR]), vmin=0.0,
                  vmax=1.0, extent=extent, interpolation="nearest")
        handles.append(Patch(facecolor=FALLEN_COLOUR, label="elite fell"))
    if points is not None and len(points):
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        ax.scatter(pts[:, 0], pts[:, 1], s=3, c="black", alpha=0.45, linewidths=0)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.8, ec="0.3"))
        handles += [Patch(facecolor="black", alpha=0.45, label="a gait's descriptors"),
                    Patch(fill=False, ls="--", ec="0.3",
                          label="grid box (its edge cells hold the gaits beyond it)")]
        xs, ys = np.append(pts[:, 0], [x0, x1]), np.append(pts[:, 1], [y0, y1])
        mx, my = 0.03 * (xs.max() - xs.min()), 0.03 * (ys.max() - ys.min())
        ax.set_xlim(xs.min() - mx, xs.max() + mx)
        ax.set_ylim(ys.min() - my, ys.max() + my)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=7,
              frameon=False)
    ax.set_xlabel("turn rate (rad/s)")
    ax.set_ylabel("forward speed (m/s)")
    return im
