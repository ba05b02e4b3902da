"""flow_slice.png as a reader sees it: the pressure panel lines up with the speed panel
(the same z axis, the same width), the colour bar belongs to the speed panel alone, both
panels have a title, and the whole vessel is in view."""

import numpy as np
import pytest

from fvsolver import load_case, run_case
from fvsolver.io.plots import flow_panels


@pytest.mark.parametrize("case, over", [
    ("capillary", {"geometry.length": 12e-6, "robots.count": 2}),
    ("y_vein", {"grid.spacing": 0.4e-3}),
])
def test_the_flow_panels_line_up_and_show_the_whole_vessel(root, case, over):
    s = run_case(load_case(root / "cases" / f"{case}.toml",
                           {**over, "oxygen.enabled": False, "output.vtk": False,
                            "output.plots": False}))
    plane = s.flow_plane()
    fig = flow_panels(plane, s.case.name)
    fig.canvas.draw()
    speed, pressure = fig.axes[0], fig.axes[1]
    a, b = speed.get_position(), pressure.get_position()
    assert a.x0 == pytest.approx(b.x0, abs=1e-3) and a.width == pytest.approx(b.width, rel=1e-2)
    assert speed.get_xlim() == pytest.approx(pressure.get_xlim())
    cbar = [ax for ax in (*fig.axes, *speed.child_axes, *pressure.child_axes)
            if ax.get_ylabel() == "|u| [mm/s]"]
    assert len(cbar) == 1 and cbar[0] in speed.child_axes
    c = cbar[0].get_position()
    assert c.y0 >= a.y0 - 1e-3 and c.y1 <= a.y1 + 1e-3  # beside the speed panel only
    assert speed.get_title() and pressure.get_title()
    lo, hi = speed.get_ylim()
    scale = 1e6 if case == "capillary" else 1e3
    fluid_x = plane["x"][np.any(plane["fluid"], axis=1)] * scale
    assert lo <= fluid_x.min() and hi >= fluid_x.max()  # no part of the vessel cut off
    import matplotlib.pyplot as plt

    plt.close(fig)
