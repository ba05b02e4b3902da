"""Power limits in the loop (the paper's mitigation section): exact equivalences, the caps
held, the balance kept, duty cycles, bad limits refused by name."""

import math
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.errors import CaseError
from fvsolver.loop import loop_case_from_dict, run_loop
from fvsolver.loop.limits import ARTERIAL_PARTS

PW = 1e-12


def _run(limits, robots=(1e12,), **over):
    case = loop_case_from_dict({"loop": {"limits": limits}},
                               {"loop.robots": list(robots),
                                "loop.placements": ["circulating"], **over})
    return case, run_loop(case)


def test_a_tenth_of_the_oxygen_is_a_tenth_of_the_robots():
    """The paper: 1e12 robots using 10 % "would have the same effect on oxygen concentration
    as 1e11 robots"; each has a tenth of a 1e11 robot's power.  Exact in the model:
    N phi k1 c = (N phi) k1 c."""
    _, res = _run([{"name": "10 %", "uptake_fraction": 0.1}], robots=(1e11, 1e12))
    tenth = next(r for r in res.limited if r.robots == 1e12).active
    full = next(tr for tr in res.circulating if tr.scenario.robots == 1e11)
    assert np.allclose(tenth.c, full.c, rtol=1e-9, atol=1e-9 * 7e22)
    assert tenth.average_power == pytest.approx(full.average_power / 10, rel=1e-9)
    assert tenth.dissipation == pytest.approx(full.dissipation, rel=1e-9)


def test_a_cap_holds_everywhere_and_binds_only_above_it():
    case, res = _run([{"name": "cap", "power_cap": 200 * PW}])
    tr = res.limited[0].active
    assert tr.power.max() <= 200 * PW * (1 + 1e-12)
    assert np.allclose(tr.power, np.minimum(tr.available, 200 * PW), rtol=1e-12)
    # the paper: it "extends the range ... but power still falls to zero before returning"
    free = res.circulating[1]
    zero = 1e-3 * PW

    def first_zero(t, p):
        return t[np.argmax(p < zero)]

    assert first_zero(tr.t, tr.power) > first_zero(free.t, free.power)
    assert tr.power[-1] < zero
    assert tr.balance_relative_error < 1e-8


def test_location_caps_by_segment_clock_and_concentration():
    """20 pW in arteries, 200 pW in capillaries, unlimited in veins (the paper's example:
    power "throughout the circulation loop"); a clock and a plasma threshold guess the
    location."""
    caps = [20 * PW, 200 * PW, math.inf]
    _, res = _run([{"name": "segment", "location_caps": caps},
                   {"name": "clock", "location_caps": caps, "location_by": "clock",
                    "vein_clock": 30.0},
                   {"name": "c", "location_caps": caps, "location_by": "concentration",
                    "vein_threshold": 4e22}])
    seg, clock, conc = (r.active for r in res.limited)
    parts = np.array([res.segments[j].part for j in seg.segment])
    arterial = np.isin(parts, ARTERIAL_PARTS)
    capillary = parts == "body capillary"
    assert np.all(seg.power[arterial] <= 20 * PW * (1 + 1e-12))
    assert np.all(seg.power[capillary] <= 200 * PW * (1 + 1e-12))
    veins = ~arterial & ~capillary
    assert np.allclose(seg.power[veins], seg.available[veins], rtol=1e-12)
    assert seg.power[-1] > 50 * PW  # power to the end of the loop (unlimited: depleted)
    assert res.circulating[1].power[-1] < 1e-3 * PW
    early, late = clock.t < 30.0, clock.t > 30.0
    assert np.all(clock.power[early] <= 20 * PW * (1 + 1e-12))
    assert np.allclose(clock.power[late], clock.available[late], rtol=1e-12)
    high = conc.c >= 4e22
    assert np.all(conc.power[high] <= 20 * PW * (1 + 1e-12))
    assert np.allclose(conc.power[~high], conc.available[~high], rtol=1e-12)
    for tr in (seg, clock, conc):
        assert tr.balance_relative_error < 1e-8


def test_duty_cycles_independent_and_synchronized():
    """One circuit in two: independent is half the robots active on every circuit;
    synchronized is every robot on one circuit and none on the next (the lung restores the
    blood between), so the blood oscillates; a robot's power over the two circuits is half
    its active circuit's."""
    _, res = _run([{"name": "ind", "duty_every": 2},
                   {"name": "sync", "duty_every": 2, "duty_mode": "synchronized"}],
                  robots=(5e11, 1e12))
    ind = next(r for r in res.limited if r.limit.name == "ind" and r.robots == 1e12)
    sync = next(r for r in res.limited if r.limit.name == "sync" and r.robots == 1e12)
    half = next(tr for tr in res.circulating if tr.scenario.robots == 5e11)
    full = next(tr for tr in res.circulating if tr.scenario.robots == 1e12)
    assert np.allclose(ind.active.c, half.c, rtol=1e-9)
    assert np.allclose(sync.active.c, full.c, rtol=1e-9)
    assert np.allclose(sync.idle.c, res.circulating[0].c, rtol=1e-12)
    case = res.case
    for r in (ind, sync):
        row = r.row(case)
        assert row["average_power"] == pytest.approx(r.active.average_power / 2)
    assert sync.row(case)["dissipation"] == pytest.approx(
        (full.dissipation + res.circulating[0].dissipation) / 2)


@pytest.mark.parametrize("table, key", [
    ({"name": "x", "power_cap": -1}, "loop.limits[0].power_cap"),
    ({"name": "x", "uptake_fraction": 1.5}, "loop.limits[0].uptake_fraction"),
    ({"name": "x", "location_caps": [1e-12, 2e-12]}, "loop.limits[0].location_caps"),
    ({"name": "x", "location_by": "gps"}, "loop.limits[0].location_by"),
    ({"name": "x", "duty_every": 0}, "loop.limits[0].duty_every"),
    ({"name": "x", "speed": 1}, "loop.limits[0].speed"),
])
def test_bad_limits_are_refused_naming_the_key(table, key):
    with pytest.raises(CaseError) as err:
        loop_case_from_dict({"loop": {"limits": [table]}})
    assert err.value.key == key


@pytest.mark.slow  # minutes of the fast tier: the full suite runs it
def test_the_shipped_limits_case_draws_the_papers_figures(tmp_path, root):
    out = tmp_path / "lim"
    r = subprocess.run([sys.executable, "-m", "fvsolver", "loop",
                        str(root / "cases" / "circulation_limits.toml"), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    for f in ("limited_power.png", "limited_oxygen.png", "duty.png", "limits.csv"):
        assert (out / f).is_file(), f


def test_docs_list_every_limit_key(root):
    from dataclasses import fields

    from fvsolver.loop.limits import Limit

    text = (root / "docs" / "loop.md").read_text()
    missing = [f.name for f in fields(Limit) if f"`loop.limits[].{f.name}`" not in text]
    assert not missing, missing
