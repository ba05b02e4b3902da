"""PNG figures (matplotlib, imported only here, with the non-interactive Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def flow_figure(summary, path: str | Path) -> Path:
    """Speed on the mid plane y = 0 (x-z) with robot outlines, and the mean pressure along z."""
    plt = _plt()
    g = summary.geometry
    grid = g.grid
    u = summary.flow.cell_velocity()
    speed = np.linalg.norm(u, axis=-1)
    j = int(np.argmin(np.abs(grid.centers(1))))
    x, z = grid.centers(0), grid.centers(2)
    fluid = g.fluid_mask()[:, j, :]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9, 6), gridspec_kw={"height_ratios": [2, 1]})
    scale = 1e6 if grid.upper[2] - grid.origin[2] < 1e-3 else 1e3
    unit = "um" if scale == 1e6 else "mm"
    im = ax.pcolormesh(z * scale, x * scale, np.where(fluid, speed[:, j, :], np.nan) * 1e3,
                       shading="auto", cmap="viridis")
    for rb in g.robots:
        if abs(rb.center[1] - grid.centers(1)[j]) < rb.radius:
            r = np.sqrt(rb.radius ** 2 - (rb.center[1] - grid.centers(1)[j]) ** 2)
            ax.add_patch(plt.Circle((rb.center[2] * scale, rb.center[0] * scale), r * scale,
                                    fill=False, color="w", lw=1))
    ax.set_aspect("equal")
    ax.set_xlabel(f"z [{unit}]")
    ax.set_ylabel(f"x [{unit}]")
    fig.colorbar(im, ax=ax, label="|u| [mm/s]")
    ax.set_title(f"{summary.case.name}: speed on the plane y = {grid.centers(1)[j] * scale:.3g}"
                 f" {unit}")
    p = summary.flow.pressure
    cells = summary.flow.pressure_cells & g.fluid_mask()
    counts = cells.sum(axis=(0, 1))
    mean_p = np.where(counts > 0, (p * cells).sum(axis=(0, 1)) / np.maximum(counts, 1), np.nan)
    bx.plot(z * scale, mean_p, "k-")
    bx.set_xlabel(f"z [{unit}]")
    bx.set_ylabel("mean pressure [Pa]")
    bx.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
