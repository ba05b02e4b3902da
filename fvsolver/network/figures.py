"""Pictures and VTK of a network run: the network in its own coordinates (projected on the
plane of its two widest extents), each segment a line as wide as its diameter (scaled),
coloured by pressure, flow (log), HD, PO2 and robot power; the distribution of robot power
over the robots' flux; ``network.vtp`` (lines, every per-segment array as cell data).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.plots import _plt

PANELS = (("pressure", "pressure [mmHg]", False), ("flow", "|flow| [nl/min]", True),
          ("hd", "discharge hematocrit", False), ("po2", "PO2 at the outlet [mmHg]", False),
          ("power", "robot power at the outlet [pW]", False))


def _projection(xyz: np.ndarray):
    """The two coordinate axes of widest extent (a network drawn in its own plane)."""
    ext = np.ptp(xyz, axis=0)
    a, b = np.argsort(-ext)[:2]
    return xyz[:, [a, b]] * 1e3, "xyz"[a], "xyz"[b]


def network_figure(result, path: Path) -> Path:
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LogNorm

    from .formats import MMHG, NL_PER_MIN

    net, f, o = result.net, result.flow, result.oxygen
    xy, ax_a, ax_b = _projection(net.xyz)
    seg = np.stack([xy[net.start], xy[net.end]], axis=1)
    values = {"pressure": 0.5 * (f.pressure[net.start] + f.pressure[net.end]) / MMHG,
              "flow": np.abs(f.q) / NL_PER_MIN, "hd": f.hd,
              "po2": o.c_out * result.model.henry / MMHG,
              "power": result.power(o.c_out) * 1e12}
    width = 0.4 + 2.6 * net.diameter / net.diameter.max()
    span = np.ptp(xy, axis=0)
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(15, 15 * 2 / 3 * span[1] / max(span[0], 1e-12)
                                            if span[1] < span[0] else 10))
    for ax, (key, label, log) in zip(axes.flat, PANELS):
        v = values[key]
        ok = np.isfinite(v) & ((v > 0) if log else True)
        norm = LogNorm(v[ok].min(), v[ok].max()) if log and ok.any() else None
        lc = LineCollection(seg[ok], linewidths=width[ok], cmap="viridis", norm=norm)
        lc.set_array(v[ok])
        ax.add_collection(lc)
        if (~ok).any():
            ax.add_collection(LineCollection(seg[~ok], linewidths=0.4, colors="0.75"))
        ax.set_xlim(xy[:, 0].min(), xy[:, 0].max())
        ax.set_ylim(xy[:, 1].min(), xy[:, 1].max())
        ax.set_aspect("equal")
        ax.set_xlabel(f"{ax_a} [mm]")
        ax.set_ylabel(f"{ax_b} [mm]")
        ax.set_title(label)
        fig.colorbar(lc, ax=ax, shrink=0.8)
    _power_distribution(result, axes.flat[5])
    fig.suptitle(f"{result.case.name}: {net.n_segments} segments ({net.source}); line "
                 "width ~ diameter; grey: no flow")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _power_distribution(result, ax):
    """CDF over the robots passing: of each segment's outlet power, weighted by the robot
    flux through it (robots with the cells: HD |q|; with the plasma: (1 - HD) |q|)."""
    f, o = result.flow, result.oxygen
    fl = f.flowing
    q = np.abs(f.q)[fl]
    hd = np.nan_to_num(f.hd)[fl]
    w = q * hd if result.model.follow == "cells" else q * (1 - hd)
    p = result.power(o.c_out)[fl] * 1e12
    order = np.argsort(p)
    ax.plot(p[order], np.cumsum(w[order]) / w.sum(), lw=1.5)
    ax.set_xlabel("robot power at a segment's outlet [pW]")
    ax.set_ylabel("share of the robot flux (segments passed)")
    ax.set_title("power seen by passing robots")
    ax.grid(alpha=0.3)


def write_vtp(result, path: Path) -> Path:
    import pyvista as pv

    net = result.net
    lines = np.column_stack([np.full(net.n_segments, 2), net.start, net.end]).ravel()
    poly = pv.PolyData(net.xyz.astype(float), lines=lines)
    for row_key, arr in _arrays(result).items():
        poly.cell_data[row_key] = arr
    poly.save(str(path))
    return path


def _arrays(result) -> dict:
    out = {k: np.asarray(v, float) for k, v in result.columns().items()
           if k not in ("name", "from", "to")}
    out["radius"] = result.net.diameter / 2  # m: ParaView's Tube filter varies by this
    return out


def trips_figure(result, path: Path) -> Path:
    """The robots' trips: energy per transit (histogram, the average vessel marked), the
    lowest power on a trip (exact CDF and the Monte Carlo's), time below the threshold."""
    pa, mc = result.paths, result.paths["_samples"]
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    ax.hist(mc["energy"] * 1e12, bins=60, color="C0", alpha=0.8)
    ax.axvline(pa["exact"]["mean_energy"] * 1e12, color="k", lw=1.5, label="mean (exact)")
    ax.axvline(pa["average_vessel"]["energy"] * 1e12, color="C3", ls="--", lw=1.5,
               label="one average vessel")
    ax.set_xlabel("energy per transit [pJ]")
    ax.set_ylabel("trips")
    ax.legend()
    ax = axes[1]
    cdf = pa["exact"]["min_power_cdf"]
    ax.plot(np.array(cdf["power"]) * 1e12, cdf["probability"], "k", lw=2, label="exact")
    low = np.sort(mc["lowest"])
    ax.step(low * 1e12, np.arange(1, low.size + 1) / low.size, "C1", lw=1, where="post",
            label=f"Monte Carlo ({low.size} trips)")
    ax.set_xlabel("lowest power on a trip [pW]")
    ax.set_ylabel("share of trips")
    ax.legend()
    ax.grid(alpha=0.3)
    ax = axes[2]
    below = mc["below"]
    if (below > 0).any():
        ax.hist(below[below > 0], bins=40, color="C2")
    else:
        ax.text(0.5, 0.5, f"no trip falls below {pa['threshold'] * 1e12:g} pW\n(lowest "
                f"{mc['lowest'].min() * 1e12:.3g} pW; paths.threshold)", ha="center",
                va="center", transform=ax.transAxes)
    ax.set_xlabel(f"time below {pa['threshold'] * 1e12:g} pW on a trip [s]")
    ax.set_ylabel("trips")
    ax.set_title(f"{100 * np.mean(below > 0):.2g} % of trips ever below")
    fig.suptitle(f"{result.case.name}: robots' trips through the network (with the "
                 f"{result.model.follow})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def all_figures(result, staging: Path) -> list[Path]:
    out = [network_figure(result, staging / "network.png")]
    if result.paths is not None:
        out.append(trips_figure(result, staging / "trips.png"))
    return out
