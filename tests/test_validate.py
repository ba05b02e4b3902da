"""``fvsolver validate --quick`` passes every check and writes its table."""

import json

import pytest

from fvsolver.cli import main

pytestmark = pytest.mark.slow


def test_validate_quick_passes(tmp_path, capsys):
    assert main(["validate", "--quick", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "checks passed" in out and "FAIL" not in out
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["quick"] and data["passed"] and len(data["checks"]) >= 20
    assert all(c["pass"] is not False for c in data["checks"])


@pytest.mark.parametrize("p", [1.0, 2.0, 2.7])
def test_richardson_recovers_order_and_limit_on_uneven_ratios(p):
    from fvsolver.gallery import richardson

    h = (0.25, 1 / 6, 0.125)
    order, limit = richardson(h, [1.5 - 0.7 * x ** p for x in h])
    assert order == pytest.approx(p, rel=1e-9) and limit == pytest.approx(1.5, rel=1e-12)


def test_richardson_refuses_non_monotone_changes():
    import math

    from fvsolver.gallery import richardson

    assert all(math.isnan(v) for v in richardson((0.25, 0.2, 0.125), (1.0, 0.99, 0.995)))


def test_the_resistance_convergence_check_can_fail():
    from fvsolver.validate import converging

    assert converging([1.183, 1.188, 1.190]) and converging([1.183, 1.189])
    assert not converging([1.183, 1.188, 1.199])  # the changes grow
    assert not converging([1.183, 1.25])  # two grids 5.6 % apart
    assert not converging([1.5, 1.5])  # far from the paper's ~1.2
    assert not converging([1.183])  # one grid shows nothing
