import dataclasses

import pytest

from fvsolver.case import case_from_dict, load_case, load_raw, parse_override
from fvsolver.errors import CaseError


def test_every_shipped_case_loads(root):
    from fvsolver.design import load_design_case
    from fvsolver.loop import load_loop_case
    from fvsolver.network import load_network_case

    for path in sorted((root / "cases").glob("*.toml")):
        raw = load_raw(path)  # each command's cases: loop, design, network, else run
        load = (load_loop_case if "loop" in raw else load_design_case if "design" in raw
                else load_network_case if "network" in raw else load_case)
        assert load(path).name == path.stem


@pytest.mark.parametrize("command, case", [("loop", "circulation.toml"),
                                           ("design", "transport_robots.toml"),
                                           ("network", "mesentery.toml")])
def test_a_case_of_another_command_says_which_command_it_is_for(root, command, case):
    from fvsolver.design import load_design_case
    from fvsolver.loop import load_loop_case
    from fvsolver.network import load_network_case

    for load in (load_case, load_loop_case, load_design_case, load_network_case):
        if load.__module__.split(".")[1] != command:
            with pytest.raises(CaseError, match=f"fvsolver {command}"):
                load(root / "cases" / case)


def test_a_loop_case_given_to_run_says_which_command_it_is_for(root):
    with pytest.raises(CaseError, match="fvsolver loop"):
        load_case(root / "cases" / "circulation.toml")


def test_defaults_are_the_paper_values():
    c = case_from_dict({})
    assert c.geometry.kind == "capillary"
    assert (c.geometry.diameter, c.geometry.length) == (8e-6, 34e-6)
    assert (c.robots.count, c.robots.radius, c.robots.spacing) == (5, 1e-6, 5.5e-6)
    assert c.oxygen.diffusivity == 2e-9
    assert c.oxygen.c_max == 1e25 and c.oxygen.c_half == pytest.approx(3500 / 1.6e-19)
    assert c.flow.viscosity == 1.2e-3
    assert c.population.blood_volume == 5.4e-3
    vein = case_from_dict({"geometry": {"kind": "straight_vein"}})
    assert (vein.geometry.diameter, vein.geometry.length) == (2e-3, 40e-3)
    assert vein.flow.mean_speed == 2.5e-3 and vein.population.count == 1e12
    assert vein.robots.count == 0 and vein.oxygen.inlet == 0.5e22


def test_case_is_frozen():
    c = case_from_dict({})
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.robots.count = 3


def test_include_and_override(root):
    c = load_case(root / "cases" / "capillary.toml",
                  {"robots.theta_deg": 180, "grid.spacing": [2e-7, 2e-7, 2.5e-7]})
    assert c.geometry.diameter == 8e-6  # from geometries/capillary.toml
    assert c.robots.theta_deg == 180.0
    assert c.grid.spacing == (2e-7, 2e-7, 2.5e-7)


@pytest.mark.parametrize("raw, key", [
    ({"grid": {"spacng": 1e-7}}, "grid.spacng"),
    ({"robotz": {}}, "robotz"),
    ({"robots": {"radius": -1e-6}}, "robots.radius"),
    ({"robots": {"radius": 0.0}}, "robots.radius"),
    ({"robots": {"count": -2}}, "robots.count"),
    ({"robots": {"count": 2.5}}, "robots.count"),
    ({"geometry": {"kind": "torus"}}, "geometry.kind"),
    ({"flow": {"mean_speed": "fast"}}, "flow.mean_speed"),
    ({"oxygen": {"hematocrit": 1.5}}, "oxygen.hematocrit"),
    ({"oxygen": {"scheme": "centralish"}}, "oxygen.scheme"),
    ({"grid": {"spacing": [1e-7, 1e-7]}}, "grid.spacing"),
    ({"flow": {"inlet": "pressure", "outlet": "pressure"}}, "flow.outlet"),
    ({"robots": {"layout": "explicit", "count": 2, "centers": [[0, 0, 1e-5]]}}, "robots.centers"),
    ({"sweep": {"robots.theta_deg": []}}, "sweep.robots.theta_deg"),
    ({"sweep": {"robots.radius": [1e-6, -1.0]}}, "sweep.robots.radius"),
])
def test_bad_values_name_the_key(raw, key):
    with pytest.raises(CaseError) as err:
        case_from_dict(raw)
    assert err.value.key == key
    assert str(err.value).startswith(key + ":")


def test_parse_override():
    assert parse_override("robots.theta_deg=180") == ("robots.theta_deg", 180)
    assert parse_override("oxygen.red_cells=true") == ("oxygen.red_cells", True)
    assert parse_override('sweep."robots.theta_deg"=[0,90]') == ("sweep.robots.theta_deg", [0, 90])
    assert parse_override("geometry.kind=y_vein") == ("geometry.kind", "y_vein")
    with pytest.raises(CaseError):
        parse_override("robots.theta_deg")


def test_sweep_points():
    c = case_from_dict({"sweep": {"robots.theta_deg": [0, 90], "flow.mean_speed": [2e-4, 1e-3]}})
    pts = c.sweep_points()
    assert len(pts) == 4 and pts[0] == {"robots.theta_deg": 0, "flow.mean_speed": 2e-4}
    p = c.with_overrides(pts[3])
    assert p.robots.theta_deg == 90 and p.flow.mean_speed == 1e-3


def test_readme_parameter_table_is_current(root):
    from fvsolver.case import parameter_table

    text = (root / "README.md").read_text()
    block = text.split("<!-- parameter-table -->\n")[1].split("\n<!-- /parameter-table -->")[0]
    assert block == parameter_table()


def test_keys_of_another_kind_are_ignored_with_a_warning(root, caplog):
    """capillary.toml switched to a Y-vein keeps the capillary's diameter and length: they
    are not the Y-vein's keys, so they are dropped (and said), while a key of no kind is
    refused."""
    import logging

    caplog.set_level(logging.WARNING, logger="fvsolver.case")
    c = load_case(root / "cases" / "capillary.toml", {"geometry.kind": "y_vein",
                                                      "robots.count": 0})
    assert c.geometry.kind == "y_vein" and not hasattr(c.geometry, "diameter")
    assert "geometry.diameter, geometry.length: not a key of kind 'y_vein'" in caplog.text
    with pytest.raises(CaseError) as err:
        load_case(root / "cases" / "capillary.toml", {"geometry.diamter": 1e-6})
    assert err.value.key == "geometry.diamter"


def test_interface_docs_show_the_automatic_scheme_table_of_the_code(root):
    from fvsolver.oxygen.problem import auto_table_markdown

    text = (root / "docs" / "interface.md").read_text()
    block = text.split("<!-- auto-scheme-table -->\n")[1].split("\n<!-- /auto-scheme-table -->")[0]
    assert block == auto_table_markdown()


@pytest.mark.parametrize("where, red, aligned, scheme", [
    ("voxel", False, True, "exponential"), ("voxel", False, False, "exponential"),
    ("voxel", True, True, "upwind"), ("voxel", True, False, "tvd_vanalbada"),
    ("axisymmetric", False, True, "tvd_vanalbada"), ("axisymmetric", True, True, "tvd_vanalbada"),
    ("wall layer", True, False, "tvd_vanalbada")])
def test_every_path_resolves_auto_by_the_one_table(where, red, aligned, scheme):
    from fvsolver.oxygen import resolve_scheme

    assert resolve_scheme("auto", where, red, aligned).name == scheme
    named = "upwind" if where != "wall layer" else "tvd_vanalbada"  # the strip keeps its own
    assert resolve_scheme("upwind", where, red, aligned).name == named
