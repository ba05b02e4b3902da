"""The 3-D solver where the paper argues by diffusion: the share of a release a robot takes
(a / d), and robots in a group sharing oxygen (the paper's n^(-2/3))."""

import pytest

from fvsolver.design.diffusion import group_exponent, release_share, robot_group


@pytest.mark.parametrize("d", [3e-6, 4e-6, 6e-6])
def test_a_robot_takes_a_over_d_of_a_release(d):
    """Still plasma, the source a sphere of half the robot's radius at c = 1, c -> 0 far
    away: within 2 % of a / d on the coarsest grid the robot allows (4 voxels per radius),
    the mass balance closed."""
    r = release_share(d, 0.25e-6)
    assert abs(r["error_point"]) < 0.02, r
    assert abs(r["exact"] / r["a/d"] - 1) < 0.003  # a finite source is a point one already
    assert abs(r["balance"]) < 1e-9


@pytest.mark.slow
def test_the_release_share_converges_to_the_exact_two_sphere_value():
    coarse, fine = (release_share(3e-6, dx) for dx in (0.25e-6, 0.125e-6))
    assert abs(fine["error_exact"]) < 0.6 * abs(coarse["error_exact"])
    assert abs(fine["error_exact"]) < 0.005


def test_one_robot_in_the_box_corrected_to_the_open_medium_is_an_isolated_robot():
    r = robot_group(1, 0.25e-6)
    assert r["per_robot"] == pytest.approx(1.0, abs=0.01)
    assert r["per_robot_box"] > 1.1  # the box's correction is not small, and is undone


@pytest.mark.slow
def test_a_group_shares_less_than_its_robots_alone_and_no_more_than_its_hull():
    """Capacitance is monotone in the absorbing set: the group takes more than one robot
    and less than the sphere enclosing it; per robot it falls with n, at an exponent
    approaching the paper's -2/3 from above (-0.58 for n = 1, 8, 27)."""
    rows = [robot_group(k, 0.25e-6) for k in (1, 2, 3)]
    for r in rows[1:]:
        assert 1.0 < r["total"] < r["enclosing_radius"] / 1e-6, r
        assert abs(r["balance"]) < 1e-9
    per = [r["per_robot"] for r in rows]
    assert per[0] > per[1] > per[2]
    assert -2 / 3 < group_exponent(rows) < -0.5
    assert rows[2]["spread"] > 100  # the centre robot is shielded by its neighbours


def test_patches_cover_their_fraction_and_refuse_overlap():
    """The caps' total solid angle is the fraction asked (Monte Carlo over the sphere), and
    caps that would overlap, or be under a voxel, are refused by name."""
    import numpy as np

    from fvsolver.errors import GeometryError
    from fvsolver.geometry.robots import Robot, with_patches

    (rb,) = with_patches((Robot(0, (0.0, 0.0, 0.0), 1e-6),), 6, 0.1, 0.1e-6)
    x = np.random.default_rng(0).normal(size=(200000, 3))
    x *= 1e-6 / np.linalg.norm(x, axis=1)[:, None]
    assert rb.absorbs(x).mean() == pytest.approx(0.1, abs=0.003)
    with pytest.raises(GeometryError) as err:
        with_patches((Robot(0, (0.0, 0.0, 0.0), 1e-6),), 6, 0.9, 0.1e-6)
    assert err.value.key == "robots.patch_fraction"
    with pytest.raises(GeometryError) as err:
        with_patches((Robot(0, (0.0, 0.0, 0.0), 1e-6),), 6, 0.01, 0.25e-6)
    assert err.value.key == "robots.patches"


def test_a_robot_with_patches_takes_between_berg_purcell_and_the_whole_sphere():
    from fvsolver.design.diffusion import patched_robot

    small, large = (patched_robot(6, f, 0.125e-6, edge=6e-6) for f in (0.1, 0.2))
    for r in (small, large):
        assert r["berg_purcell"] < r["uptake"] < 1.0, r
        assert abs(r["balance"]) < 1e-9
    assert large["uptake"] > small["uptake"]


@pytest.mark.slow
def test_berg_purcell_holds_to_its_own_first_order_in_the_patch_radius():
    """Six caps at 16 voxels per robot radius: the computed uptake exceeds Berg & Purcell's
    by less than twice the cap radius over a (the formula's first correction is of that
    order), and the excess falls as the caps shrink (0.34, 0.18, 0.10 measured)."""
    from fvsolver.design.diffusion import patched_robot

    rows = [patched_robot(6, f, 0.0625e-6, edge=6e-6) for f in (0.1, 0.05, 0.025)]
    excess = [r["uptake"] / r["berg_purcell"] - 1 for r in rows]
    for r, e in zip(rows, excess):
        assert 0 < e < 2 * r["patch_radius_cells"] * r["dx"] / 1e-6, (r, e)
    assert excess[0] > excess[1] > excess[2]


@pytest.mark.slow
def test_flow_through_a_group_softens_its_sharing():
    """Eight robots in a 16 um tube at 1 mm/s: each takes less than one robot alone in the
    same flow, but more of it than in still plasma (0.306 there; 0.352 measured): the
    flow brings oxygen into the group."""
    from fvsolver.design.diffusion import robot_group_in_flow

    one, eight = (robot_group_in_flow(k, 1e-3, 0.25e-6) for k in (1, 2))
    share = eight["per_robot"] / one["per_robot"]
    still = robot_group(2, 0.25e-6)["per_robot"]
    assert still < share < 1.0, (share, still)
    assert abs(eight["balance"]) < 1e-8 and abs(one["balance"]) < 1e-8


@pytest.mark.slow
def test_a_source_robot_in_a_flowing_capillary_gives_a_share_red_cells_cut():
    """A robot held above the plasma (robots.values) 3 radii upstream of an absorbing one,
    in the capillary's flow: with plasma alone the share is the same at any source value
    (the problem is linear: superposition), and red cells, binding the released oxygen,
    cut the share the absorber gains."""
    from fvsolver.design.diffusion import release_share_in_flow

    one, two = (release_share_in_flow(3e-6, 0.25e-6, red_cells=False, value=v)
                for v in (1.0, 2.0))
    assert one["share"] == pytest.approx(two["share"], rel=1e-6)
    assert 0.3 < two["share"] < 1.0 and two["released"] > 0
    red = release_share_in_flow(3e-6, 0.25e-6, red_cells=True)
    assert red["share"] < 0.6 * two["share"]
    assert max(one["balance"], two["balance"], red["balance"]) < 1e-8


@pytest.mark.parametrize("values, words", [([1.0], "1 values for 2 robots"),
                                           ([1.0, -1.0], "must be >= 0")])
def test_bad_robot_values_are_refused_naming_the_key(values, words):
    from fvsolver.case import case_from_dict
    from fvsolver.errors import CaseError
    from fvsolver.geometry import build_geometry

    with pytest.raises(CaseError) as err:
        case = case_from_dict({"robots": {"count": 2, "values": values}})
        build_geometry(case)
    assert "robots.values" in str(err.value) and words in str(err.value)
