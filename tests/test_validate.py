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
