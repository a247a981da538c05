"""Conservation, Bonet-Lok correction, viscosity, elastic waves and energy of the SPH core."""

import dataclasses

import numpy as np
import pytest

from pyexp import lattice, sph, verification
from pyexp.materials import basalt
from pyexp.sph import Numerics
from pyexp.state import ParticleState

from helpers import evaluate_against_saved


def test_pair_forces_conserve_linear_momentum_to_round_off():
    b = verification.momentum_budget(verification.random_cube())
    assert b["force_rel"] < 1e-14


def test_central_forces_conserve_angular_momentum_to_round_off():
    # pressure and artificial viscosity act along the line of centres
    b = verification.momentum_budget(verification.random_cube(deviatoric=False))
    assert b["torque_rel"] < 1e-14


def test_deviatoric_torque_is_discretisation_error_only():
    # Eq. (2) with anisotropic stress conserves angular momentum only up to the discretisation
    # error of the uncorrected kernel gradient (Bonet & Lok 1999); it must still be small.
    b = verification.momentum_budget(verification.random_cube())
    assert 0.0 < b["torque_rel"] < 1e-2


def test_energy_exchange_is_exact_for_uniform_density():
    # sum m v.a + sum m du/dt = 0: Eqs. (2) and (3) exchange energy exactly when rho_i = rho_j
    b = verification.momentum_budget(verification.random_cube(uniform_density=True))
    assert b["energy_rate_rel"] < 1e-13
    b = verification.momentum_budget(verification.random_cube())
    assert b["energy_rate_rel"] < 1e-3


def _corrected(state):
    state.numerics = dataclasses.replace(state.numerics, stress_force="corrected")
    return state


def test_corrected_stress_force_conserves_angular_momentum_to_round_off():
    # Numerics.stress_force = "corrected": the deviatoric force (1/rho_i) V_j (S_i L_i + S_j L_j)
    # . grad_i W_ij has zero total torque because sum_j V_j L_i grad_i W_ij (x) (x_j - x_i) = I
    # (fortran/sph_solid.f90); on the same anisotropic cube Eq. (2) leaves ~2e-4
    paper = verification.momentum_budget(verification.random_cube())
    b = verification.momentum_budget(_corrected(verification.random_cube()))
    assert b["torque_rel"] < 1e-12 < 1e-6 < paper["torque_rel"]
    assert b["force_rel"] < 1e-14
    # exactness needs L_i M_i = I: with the correction off (L = I) the torque comes back
    off = verification.random_cube()
    off.numerics = dataclasses.replace(off.numerics, stress_force="corrected", bonet_lok=False)
    assert verification.momentum_budget(off)["torque_rel"] > 1e-6


def test_corrected_stress_force_exchanges_energy_exactly_for_any_density():
    # sum m v.a + sum m du/dt = 0 with the heating S_i : (A_i L_i) / rho_i that comes out of the
    # kernels' du, also where rho_i != rho_j (Eq. 2 and 3 leave ~2e-5 there)
    paper = verification.momentum_budget(verification.random_cube())
    for options in ({}, {"uniform_density": True}):
        b = verification.momentum_budget(_corrected(verification.random_cube(**options)))
        assert b["energy_rate_rel"] < 1e-12, options
    assert paper["energy_rate_rel"] > 1e-8


def test_corrected_stress_force_changes_only_the_deviatoric_part():
    # without deviatoric stress both forms are Eq. (2)'s pressure and viscosity, to round-off;
    # the stress rate and drho do not depend on the force at all
    a = verification.random_cube(deviatoric=False)
    b = _corrected(verification.random_cube(deviatoric=False))
    sph.derivatives(a)
    sph.derivatives(b)
    for name in ("acc", "du"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.abs(x - y).max() <= 1e-13 * np.abs(x).max(), name
    assert np.array_equal(a.drho, b.drho) and np.abs(a.ds - b.ds).max() <= 1e-14 * np.abs(a.ds).max()
    # with stress, the force differs (the option took effect)
    a, b = verification.random_cube(), _corrected(verification.random_cube())
    sph.derivatives(a)
    sph.derivatives(b)
    assert np.abs(a.acc - b.acc).max() > 1e-3 * np.abs(a.acc).max()


def test_paper_stress_force_is_bit_for_bit_the_code_before_the_option():
    # tests/data/paper_derivatives.npz: the default's derivatives and velocity gradient as
    # computed by the code before Numerics.stress_force existed (commit c05f921); the same build
    # must reproduce them to the bit (elsewhere: skipped)
    got, ref = evaluate_against_saved("paper_derivatives.npz", "make_paper_reference")
    assert set(got) == set(ref)
    for name in sorted(ref):
        assert np.array_equal(got[name], ref[name]), name


def test_bad_stress_force_is_rejected():
    with pytest.raises(ValueError, match=r"Numerics.stress_force = 'Corrected' must be one of "
                                         r"'paper', 'corrected'"):
        Numerics(stress_force="Corrected")
    with pytest.raises(ValueError, match=r"Numerics.pair_precision = 'single' must be 'double'"):
        Numerics(stress_force="corrected", pair_precision="single")


def test_stress_force_at_its_default_leaves_ids_alone():
    from pyexp import config
    assert "stress_force" not in sph.identity_fields(Numerics())
    assert sph.identity_fields(Numerics(stress_force="corrected"))["stress_force"] == "corrected"
    # the default RunConfig's id from before the field existed (see tests/test_pair_precision.py)
    before = dataclasses.replace(config.RunConfig(), numerics=Numerics(c_cfl=0.5))
    assert config.run_id(before) == "ca22e24e01ad34c4"
    corrected = dataclasses.replace(before, numerics=Numerics(c_cfl=0.5, stress_force="corrected"))
    assert config.run_id(corrected) != "ca22e24e01ad34c4"
    overridden = config.apply_overrides(before, {"numerics.stress_force": "corrected"})
    assert overridden.numerics.stress_force == "corrected"


def _pair(separation, closing_speed):
    mat = basalt()
    h = 100.0
    x = np.array([[-0.5 * separation, 0, 0], [0.5 * separation, 0, 0]])
    v = np.array([[0.5 * closing_speed, 0, 0], [-0.5 * closing_speed, 0, 0]])
    return ParticleState(x=x, v=v, m=np.full(2, mat.rho0 * h**3), rho=np.full(2, mat.rho0),
                         u=np.zeros(2), h=h, materials=(mat,))


def test_viscosity_decelerates_and_heats_approaching_pair():
    state = _pair(100.0, 10.0)
    sph.derivatives(state)
    assert state.acc[0, 0] < 0 < state.acc[1, 0]      # both decelerated
    assert state.du[0] > 0 and state.du[1] > 0
    assert state.acc[0, 0] == pytest.approx(-state.acc[1, 0], rel=1e-15, abs=0)
    # receding pair: no viscosity, and at rho0, u = 0 no pressure: no force, no heating
    state = _pair(100.0, -10.0)
    sph.derivatives(state)
    assert np.all(state.acc == 0) and np.all(state.du == 0)


@pytest.mark.parametrize("separation", [10.0, 80.0, 150.0, 260.0, 299.0, 301.0])
def test_pair_force_is_eq2_with_the_kernel_modules_gradient(separation):
    # The pair loop writes the kernel gradient out (for speed); a compressed pair at rest with
    # no stress must feel a_i = -m_j (p_i/rho_i^2 + p_j/rho_j^2) g (x_i - x_j), Eq. (2), with
    # g from the kernel module (pyexp.sph.kernel_values), inside the support and (0) beyond it
    from pyexp.eos import tillotson
    state = _pair(separation, 0.0)
    state.rho[:] = 1.001 * state.materials[0].rho0
    sph.kernels().invalidate_neighbours()
    sph.derivatives(state)
    p = tillotson(state.rho, state.u, state.materials[0])[0]
    g = sph.kernel_values(np.array([separation]), state.h)[1][0]
    dx = state.x[0, 0] - state.x[1, 0]
    expected = -state.m[1] * 2.0 * p[0] / state.rho[0] ** 2 * g * dx
    assert state.acc[0, 0] == pytest.approx(expected, rel=1e-12, abs=1e-300)
    assert (expected == 0.0) == (separation >= 3.0 * state.h)


def test_rigid_rotation_has_no_strain_rate_with_bonet_lok():
    fig = verification.rigid_rotation()
    assert fig["bonet_lok_fallbacks"] == 0
    assert fig["max_strain_rate_over_omega"] < 1e-10
    assert fig["max_rotation_error_over_omega"] < 1e-10
    # the stress that grows is only the second-order error of straight-line motion
    assert fig["max_deviatoric_stress_pa"] < fig["second_order_stress_scale_pa"]
    uncorrected = verification.rigid_rotation(corrected=False)
    assert uncorrected["max_strain_rate_over_omega"] > 0.05        # the test can fail
    assert uncorrected["max_deviatoric_stress_pa"] > 100 * fig["max_deviatoric_stress_pa"]


def test_rigid_rotation_has_no_strain_rate_with_the_corrected_stress_force():
    fig = verification.rigid_rotation(stress_force="corrected")
    assert fig["bonet_lok_fallbacks"] == 0
    assert fig["max_strain_rate_over_omega"] < 1e-10
    assert fig["max_deviatoric_stress_pa"] < fig["second_order_stress_scale_pa"]


def test_jaumann_terms_rotate_a_stress_with_the_spin():
    # uniform S0 in a rigidly spinning body: Eq. (8) gives dS/dt = W S0 - S0 W exactly (no strain)
    state = lattice.sphere(3000, 10e3, numerics=verification.NO_GRAVITY, jitter=0.3, seed=2)
    omega = np.array([1e-3, -2e-3, 3e-3])
    state.v[:] = np.cross(omega, state.x)
    s0 = np.array([[2.0, 0.5, -0.3], [0.5, -1.0, 0.7], [-0.3, 0.7, -1.0]]) * 1e6
    state.s[:] = [s0[0, 0], s0[1, 1], s0[2, 2], s0[0, 1], s0[0, 2], s0[1, 2]]
    sph.derivatives(state)
    spin = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    expected = spin @ s0 - s0 @ spin
    expected6 = [expected[0, 0], expected[1, 1], expected[2, 2], expected[0, 1], expected[0, 2], expected[1, 2]]
    scale = np.abs(expected).max()
    np.testing.assert_allclose(state.ds, np.tile(expected6, (state.n, 1)), atol=1e-9 * scale, rtol=0)


def test_bonet_lok_falls_back_for_isolated_and_degenerate_particles():
    mat = basalt()
    body = lattice.sphere(500, 500.0, mat, Numerics(), jitter=0.2)
    isolated = np.array([[1e6, 0, 0]])
    line = np.array([[0, 1e6, 0], [50, 1e6, 0], [100, 1e6, 0]])   # collinear: M has rank 1
    x = np.vstack([body.x, isolated, line])
    n = x.shape[0]
    state = ParticleState(x=x, v=np.random.default_rng(0).normal(0, 1, (n, 3)),
                          m=np.full(n, body.m[0]), rho=np.full(n, mat.rho0), u=np.zeros(n),
                          h=body.h, materials=(mat,))
    grad, n_fallback = sph.velocity_gradient(state)
    assert n_fallback >= 4
    assert np.all(np.isfinite(grad))
    assert np.all(grad[body.n] == 0)          # no neighbours: no gradient
    sph.advance(state, 3)
    assert np.all(np.isfinite(state.x)) and np.all(np.isfinite(state.s))


def test_longitudinal_wave_speed_in_a_bar():
    fig = verification.elastic_wave_speed()
    assert fig["distance_spacings"] > 8
    assert abs(fig["relative_error"]) < 0.05


def test_longitudinal_wave_speed_in_a_bar_with_the_corrected_stress_force():
    fig = verification.elastic_wave_speed(stress_force="corrected")
    assert fig["distance_spacings"] > 8
    assert abs(fig["relative_error"]) < 0.05


def test_corrected_stress_force_is_stable_in_elastic_oscillation_below_its_courant_limit():
    # The corrected force carries L_j (eigenvalues 2-3 in the outer shell) into the force, and
    # the breathing sphere is stable with it only up to c_cfl ~ 0.5 (the default 0.55 grows a
    # surface mode within 12 periods; pyexp.sph.Numerics, stress_force): at 0.45 it holds
    numerics = dataclasses.replace(verification.NO_GRAVITY, stress_force="corrected", c_cfl=0.45)
    fig = verification.energy_oscillation(periods=12.0, numerics=numerics)
    assert fig["min_over_max_kinetic"] < 0.1
    assert fig["max_energy_error_over_max_kinetic"] < 0.03


def test_total_energy_conserved_in_elastic_oscillation():
    fig = verification.energy_oscillation(periods=2.0)
    assert fig["min_over_max_kinetic"] < 0.1            # it really oscillated
    assert fig["max_energy_error_over_max_kinetic"] < 0.03
    # the error is the integrator's: it falls at least as dt^2 when dt is halved
    finer = verification.energy_oscillation(periods=2.0, numerics=Numerics(c_cfl=0.25, self_gravity=False))
    assert finer["max_energy_error_over_max_kinetic"] < fig["max_energy_error_over_max_kinetic"] / 4


@pytest.mark.slow
def test_wave_speed_error_is_dispersion_that_converges():
    narrow = verification.elastic_wave_speed(shape=(160, 24, 24), width=4.0, steps=24)
    wide = verification.elastic_wave_speed(shape=(160, 24, 24), width=8.0, steps=24)
    assert abs(wide["relative_error"]) < abs(narrow["relative_error"]) / 3
    assert abs(wide["relative_error"]) < 0.02


@pytest.mark.parametrize("bad, message", [
    (dict(c_cfl=0.0), r"Numerics.c_cfl = 0.0 must be > 0"),
    (dict(cfl_speed="sound"), r"Numerics.cfl_speed = 'sound'"),
    (dict(kernel_support=1.0), r"Numerics.kernel_support = 1.0"),
    (dict(crack_size_factor=-1.0), r"Numerics.crack_size_factor = -1.0"),
    (dict(damage_flaw_exponent=0.0), r"Numerics.damage_flaw_exponent = 0.0"),
    (dict(damage_flaw_exponent=2.0), r"Numerics.damage_flaw_exponent = 2.0"),
    (dict(gravity_every=-1), r"Numerics.gravity_every = -1"),
    (dict(alpha_vis=float("nan")), r"Numerics.alpha_vis = nan is not finite"),
])
def test_bad_numerics_are_a_clear_error_naming_the_field(bad, message):
    with pytest.raises(ValueError, match=message):
        Numerics(**bad)
