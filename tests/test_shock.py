"""Planar shocks in strengthless basalt (pyexp.verification.planar_shock_run) against the
Tillotson Hugoniot computed independently in tests/hugoniot.py.

A piston (fixed particles at u_p) drives a shock into a lattice block; U_s is fitted to the
front of the central column, u and rho are measured behind it (see planar_shock's docstring).
The fast tests run a 22 x 28 x 28 block (1 and 5 km/s, ~10 s together); the slow one the
verification problem's 34 x 44 x 44 block at all five speeds.

Tolerances, from what was measured (22 x 28 x 28; 34 x 44 x 44 in the README):
- 1 km/s, against the Hugoniot of the piston speed: U_s -1.7 %, rho -1.9 %, u = 0.96 u_p;
  bound 3 %.
- 5 km/s, against the Hugoniot of the particle speed measured behind the front (the shock's
  own jump, what the artificial viscosity is responsible for): U_s -2.4 %, rho +2.7 %; bound
  5 %. Against the piston speed U_s is 11 % low, because the piston delivers only 0.88 u_p
  (the first material planes pass through it): an expected failure here, strict, so that a
  fix shows.
"""

import pytest

from hugoniot import hugoniot_state
from pyexp.materials import basalt
from pyexp.verification import planar_shock, planar_shock_run, tillotson_hugoniot
from pyexp.verification.problems import LATERAL_RELEASE_RATIO, NO_GRAVITY

MAT = basalt()
FAST_SHAPE = (22, 28, 28)


def _reference(u):
    s = hugoniot_state(u, MAT)
    return s["u_s"], s["rho"] / MAT.rho0


@pytest.fixture(scope="module")
def shock_1():
    return planar_shock_run(1000.0, shape=FAST_SHAPE)


@pytest.fixture(scope="module")
def shock_5():
    return planar_shock_run(5000.0, shape=FAST_SHAPE)


@pytest.mark.parametrize("u_p", (500.0, 1000.0, 2000.0, 3000.0, 5000.0))
def test_the_problems_hugoniot_is_the_independent_one(u_p):
    mine, ref = tillotson_hugoniot(u_p, MAT), hugoniot_state(u_p, MAT)
    assert mine["u_s"] == pytest.approx(ref["u_s"], rel=1e-9)
    assert mine["rho"] == pytest.approx(ref["rho"], rel=1e-9)


def test_the_problem_runs_without_strength_gravity_or_fracture():
    assert NO_GRAVITY.self_gravity is False and NO_GRAVITY.fracture is False


def test_a_1_km_s_shock_matches_the_hugoniot_of_the_piston(shock_1):
    u_s, rho = _reference(1000.0)
    assert shock_1["u_s"] == pytest.approx(u_s, rel=0.03)
    assert shock_1["rho_over_rho0"] == pytest.approx(rho, rel=0.03)
    assert shock_1["u_behind_over_u_p"] == pytest.approx(1.0, abs=0.05)
    assert shock_1["samples"] >= 8
    # the free sides' release has not reached the measured column
    assert shock_1["lateral_ratio"] < LATERAL_RELEASE_RATIO


def test_a_5_km_s_shock_lies_on_the_hugoniot_of_its_particle_speed(shock_5):
    u = shock_5["u_behind_over_u_p"] * 5000.0
    u_s, rho = _reference(u)
    assert shock_5["u_s"] == pytest.approx(u_s, rel=0.05)
    assert shock_5["rho_over_rho0"] == pytest.approx(rho, rel=0.05)
    assert shock_5["samples"] >= 8
    assert shock_5["lateral_ratio"] < LATERAL_RELEASE_RATIO


@pytest.mark.xfail(strict=True, reason="from 2 km/s the first material planes pass through the "
                   "velocity-held piston, which then delivers ~0.9 u_p (U_s 11 % low at 5 km/s)")
def test_a_5_km_s_shock_matches_the_hugoniot_of_the_piston(shock_5):
    u_s, _ = _reference(5000.0)
    assert shock_5["u_s"] == pytest.approx(u_s, rel=0.03)


def test_a_mislabelled_piston_speed_fails(shock_1):
    # the bound distinguishes neighbouring speeds: 1 km/s read as 1.2 or 0.8 km/s fails
    for label in (1200.0, 800.0):
        assert shock_1["u_s"] != pytest.approx(_reference(label)[0], rel=0.03)


@pytest.mark.slow
def test_planar_shocks_from_half_to_5_km_s():
    fig = planar_shock()
    for row in fig["rows"]:
        u = row["u_behind_over_u_p"] * row["u_p"]
        u_s, rho = _reference(u)
        assert row["u_s"] == pytest.approx(u_s, rel=0.05), row
        assert row["rho_over_rho0"] == pytest.approx(rho, rel=0.05), row
        assert row["lateral_ratio"] < LATERAL_RELEASE_RATIO, row
        if row["u_p"] <= 1000.0:
            assert row["u_s"] == pytest.approx(_reference(row["u_p"])[0], rel=0.03), row


def test_the_piston_leaks_where_the_kernel_force_peaks_and_a_smaller_h_stops_it(shock_5):
    # the Gaussian pair force |grad W| ~ r exp(-r^2 / h^2) peaks at r = h / sqrt(2): at 5 km/s
    # the shocked planes are 1 / 1.77 spacing apart, below that peak at h = 1 spacing (the
    # study's) and above it at h = 0.7 spacing. Measured (22 x 28 x 28): u = 0.885 u_p at
    # h 1.0, 0.99 u_p at h 0.7 (and 0.86 at h 0.8, where 1/1.77 is at the peak, 0.706 h)
    from dataclasses import replace

    from pyexp import simulation

    small_h = planar_shock_run(5000.0, shape=FAST_SHAPE,
                               numerics=replace(NO_GRAVITY, plasticity=False, h_factor=0.7))
    assert shock_5["u_behind_over_u_p"] < 0.9
    assert small_h["u_behind_over_u_p"] == pytest.approx(1.0, abs=0.03)
    # and the run's warning says where that starts: a planar basalt-basalt impact at 5 km/s
    # (u_p = 2.5 km/s) compresses to 1.54 > sqrt(2), at 3 km/s to 1.38 < sqrt(2)
    _, rho = _reference(2500.0)
    assert rho > simulation.KERNEL_FORCE_PEAK_COMPRESSION > _reference(1500.0)[1]
    from pyexp import config as cfg

    warned = [simulation.numerical_warnings(cfg.apply_overrides(cfg.RunConfig(), {
        "impact.v_imp": v, "numerics.h_factor": h})) for v, h in ((5000, 1.0), (3000, 1.0), (5000, 0.7))]
    assert [bool(w) for w in warned] == [True, False, False]
    assert "numerics.h_factor <= 0.92" in warned[0][0]
    # the corrected stress force beyond its measured Courant limit warns, inside it not
    corrected = [simulation.numerical_warnings(cfg.apply_overrides(cfg.RunConfig(), {
        "numerics.stress_force": "corrected", "numerics.c_cfl": c})) for c in (0.55, 0.45)]
    assert len(corrected[0]) == 1 and "numerics.c_cfl <= 0.45" in corrected[0][0]
    assert corrected[1] == []
