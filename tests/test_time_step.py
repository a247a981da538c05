"""The time step of Eq. (A.3) and Numerics.cfl_particles: which particles limit it.

Each dt the kernels take is compared with a brute-force evaluation of
dt = c_cfl h / max_i sqrt(c_s,i^2 + 4/3 mu / rho_i) over the particles that should count, found
independently with scipy's KD-tree.
"""

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyexp import config, sph
from pyexp.materials import basalt
from pyexp.sph import Numerics
from pyexp.state import ParticleState

from helpers import evaluate_against_saved

H = 100.0


def _state(extra_x, extra_rho, numerics):
    """A 6^3 lattice cube at rho0 (spacing h) plus extra particles at the given densities."""
    mat = basalt()
    grid = np.arange(6) * H
    cube = np.array(np.meshgrid(grid, grid, grid, indexing="ij")).reshape(3, -1).T
    x = np.vstack([cube, np.asarray(extra_x, dtype=float).reshape(-1, 3)])
    rho = np.concatenate([np.full(len(cube), mat.rho0), extra_rho])
    n = len(x)
    return ParticleState(x=x, v=np.zeros((n, 3)), m=np.full(n, mat.rho0 * H**3), rho=rho,
                         u=np.full(n, 1e3), h=H, materials=(mat,), numerics=numerics)


def _first_dt(state):
    """The dt of the kernels' first step, and the sound speeds and densities it was taken from."""
    sph.derivatives(state)
    before = (state.cs.copy(), state.rho.copy())
    return sph.advance(state, 1)["dt"], before


def _brute_force_dt(state, before, numerics, counted):
    cs, rho = before
    mu = state.materials[0].shear_modulus
    c2 = cs[counted] ** 2 + 4.0 / 3.0 * mu / rho[counted]
    return numerics.c_cfl * state.h / np.sqrt(c2.max())


def _has_neighbour(x, r):
    tree = cKDTree(x)
    return np.array([len(tree.query_ball_point(p, r)) > 1 for p in x])


NUMERICS = Numerics(self_gravity=False, fracture=False, plasticity=False)
#: an escaped particle (alone, at the density it left with), a pair of expanded particles, and
#: one at 3.1 h from the cube's corner: in its Verlet list (3.25 h), beyond the support (3 h)
FAR_X = [[1e5, 0, 0], [-1e5, 0, 0], [-1e5 + 2 * H, 0, 0], [-3.1 * H, 0, 0]]
FAR_RHO = np.array([45.0, 300.0, 300.0, 40.0])


@pytest.mark.parametrize("cfl_particles", ["all", "interacting"])
def test_time_step_is_eq_a3_over_the_particles_that_count(cfl_particles):
    numerics = dataclasses.replace(NUMERICS, cfl_particles=cfl_particles)
    state = _state(FAR_X, FAR_RHO, numerics)
    dt, cs = _first_dt(state)
    if cfl_particles == "all":
        counted = np.ones(state.n, dtype=bool)
    else:   # within the kernel's support of another particle
        counted = _has_neighbour(state.x, numerics.kernel_support * H)
        assert counted.sum() == state.n - 2      # the escaped one and the one at 3.1 h left out
    expected = _brute_force_dt(state, cs, numerics, counted)
    assert dt == pytest.approx(expected, rel=1e-14)


def test_interacting_steps_are_set_by_the_expanded_pair_not_the_lone_particle():
    # the expanded pair has neighbours (each other), so it still limits dt; the lone particle
    # at 45 kg/m^3 would have set a step 2.6 times shorter
    dts = {}
    for rule in ("all", "interacting"):
        numerics = dataclasses.replace(NUMERICS, cfl_particles=rule)
        dts[rule], cs = _first_dt(_state(FAR_X, FAR_RHO, numerics))
    assert dts["interacting"] / dts["all"] == pytest.approx(np.sqrt(300.0 / 40.0), rel=1e-3)
    numerics = dataclasses.replace(NUMERICS, cfl_particles="interacting")
    no_pair, cs = _first_dt(_state(FAR_X[:1], FAR_RHO[:1], numerics))
    bulk = _state([], np.zeros(0), NUMERICS)
    bulk_dt, _ = _first_dt(bulk)
    # without the pair the cube alone sets it (the two rules' loops may round c^2 one unit in
    # the last place apart: the compiler fuses the multiply-add in one and not the other)
    assert no_pair == pytest.approx(bulk_dt, rel=1e-15)


def test_interacting_steps_do_not_depend_on_what_ran_in_between():
    # the rule reads the Verlet lists: they must be made valid for this state at every step,
    # whatever built them last (a restart, another state of the same size), or the steps differ
    numerics = dataclasses.replace(NUMERICS, cfl_particles="interacting")
    far_x, far_rho = FAR_X[:3], FAR_RHO[:3]     # the lone particle is the one that would set dt
    straight = _state(far_x, far_rho, numerics)
    sph.advance(straight, 6)
    split = _state(far_x, far_rho, numerics)
    sph.advance(split, 3)
    other = _state(np.array(far_x) * [1e-3, 1, 1], far_rho, numerics)   # all near the cube
    sph.advance(other, 1)
    sph.advance(split, 3)
    assert split.t == straight.t
    for name in ("x", "v", "rho", "u", "s"):
        assert np.array_equal(getattr(split, name), getattr(straight, name)), name


def test_interacting_counts_every_particle_when_none_has_a_neighbour():
    x = [[i * 1e5, 0, 0] for i in range(4)]
    rho = np.array([45.0, 100.0, 300.0, 2000.0])
    dts = {}
    for rule in ("all", "interacting"):
        numerics = dataclasses.replace(NUMERICS, cfl_particles=rule)
        mat = basalt()
        state = ParticleState(x=np.array(x, dtype=float), v=np.zeros((4, 3)),
                              m=np.full(4, mat.rho0 * H**3), rho=rho, u=np.full(4, 1e3), h=H,
                              materials=(mat,), numerics=numerics)
        dts[rule], cs = _first_dt(state)
        assert np.isfinite(dts[rule]) and dts[rule] > 0
    assert dts["interacting"] == dts["all"]
    assert dts["all"] == pytest.approx(_brute_force_dt(state, cs, NUMERICS, np.ones(4, bool)),
                                       rel=1e-14)


def test_bad_cfl_particles_is_rejected_naming_the_value():
    with pytest.raises(ValueError, match=r"Numerics.cfl_particles = 'isolated' must be one of "
                                         r"'all', 'interacting'"):
        Numerics(cfl_particles="isolated")


def test_cfl_particles_at_its_default_leaves_ids_alone():
    assert "cfl_particles" not in sph.identity_fields(Numerics())
    assert sph.identity_fields(Numerics(cfl_particles="interacting"))["cfl_particles"] == "interacting"
    # the default RunConfig's id from before the field existed (tests/test_sph.py)
    before = dataclasses.replace(config.RunConfig(), numerics=Numerics(c_cfl=0.5))
    assert config.run_id(before) == "ca22e24e01ad34c4"
    overridden = config.apply_overrides(before, {"numerics.cfl_particles": "interacting"})
    assert overridden.numerics.cfl_particles == "interacting"
    assert config.run_id(overridden) != "ca22e24e01ad34c4"


def test_default_steps_are_bit_for_bit_the_code_before_cfl_particles():
    # tests/data/paper_steps.npz: every dt and the final state of 30 default steps (10 with the
    # bulk speed), computed by the code before Numerics.cfl_particles existed (commit 7f6d7e7);
    # the same build must reproduce them to the bit (elsewhere: skipped). A first version of
    # the option formed c^2 in two statements, and the compiler then fused it differently: dt
    # moved by one unit in the last place, and with it every run.
    got, ref = evaluate_against_saved("paper_steps.npz", "make_steps_reference")
    assert set(got) == set(ref)
    for name in sorted(ref):
        assert np.array_equal(got[name], ref[name]), name
