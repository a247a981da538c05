"""The checked Fortran boundary: OpenMP regions with default(none), errors returned as codes and
raised as KernelError, Python's mirrors of the extension's sizes and orders, and stand-alone EoS
calls that leave a run's material table alone."""

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pyexp import eos, ic, lattice, sph
from pyexp.materials import basalt, softened

FORTRAN = Path(__file__).resolve().parents[1] / "fortran"


def _omp_directives(text):
    """(line number, directive text with its continuation lines joined) of every !$omp line."""
    lines = text.splitlines()
    out, i = [], 0
    while i < len(lines):
        line = lines[i].strip()
        if line.lower().startswith("!$omp"):
            start, joined = i + 1, line[5:].strip()
            while joined.endswith("&") and i + 1 < len(lines):
                i += 1
                joined = joined[:-1] + " " + lines[i].strip()[5:].strip()
            out.append((start, joined.lower()))
        i += 1
    return out


def test_every_parallel_region_and_task_has_default_none():
    regions, missing = 0, []
    for path in sorted(FORTRAN.glob("*.f90")):
        for line, directive in _omp_directives(path.read_text()):
            if re.match(r"(parallel|task)\b", directive):
                regions += 1
                if "default(none)" not in directive.replace(" ", ""):
                    missing.append(f"{path.name}:{line}: !$omp {directive}")
    assert regions >= 28
    assert not missing, "OpenMP regions without default(none):\n" + "\n".join(missing)


def test_no_stop_statement_in_the_kernels():
    # a stop inside the extension ends the Python interpreter: errors are returned as codes
    found = []
    for path in sorted(FORTRAN.glob("*.f90")):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            code = line.split("!", 1)[0]
            if re.search(r"(^|[\s;)])(error\s+)?stop\b", code, re.IGNORECASE):
                found.append(f"{path.name}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


# ----------------------------------------------------------------------------------------------
# what Python mirrors of the extension

def test_python_mirrors_match_the_extension():
    k = sph.kernels()
    n_materials, n_timers, n_derivative, n_advance, n_gravity, n_errors, n_record = k.kernel_layout()
    assert n_materials == sph.MAX_MATERIALS
    assert sph._phase_names(k) == sph.PHASES and n_timers == len(sph.PHASES)
    assert (n_derivative, n_advance, n_gravity) == (len(sph.DERIVATIVE_STATS), len(sph.ADVANCE_STATS),
                                                    len(sph.GRAVITY_STATS))
    assert sorted(sph.ERROR_MESSAGES) == list(range(1, n_errors + 1))
    assert sph.material_table().shape == (sph.MAX_MATERIALS, n_record)
    sph.check_layout(k)


@pytest.mark.parametrize("name, value", [
    ("MAX_MATERIALS", 7),
    ("PHASES", tuple(reversed(sph.PHASES))),
    ("ADVANCE_STATS", sph.ADVANCE_STATS[:-1]),
    ("DERIVATIVE_STATS", sph.DERIVATIVE_STATS + ("extra",)),
    ("GRAVITY_STATS", sph.GRAVITY_STATS[1:]),
    ("ERROR_MESSAGES", {1: "one"}),
])
def test_a_stale_mirror_is_an_import_error(monkeypatch, name, value):
    monkeypatch.setattr(sph, name, value)
    with pytest.raises(ImportError, match="does not match pyexp.sph"):
        sph.check_layout(sph.kernels())


def test_statistics_arrays_have_the_lengths_python_names():
    k = sph.kernels()
    _, _, n_derivative, n_advance, n_gravity, _, _ = k.kernel_layout()
    state = lattice.sphere(400, 5e3, jitter=0.1)
    sph.configure(state.numerics, state.materials)
    stats, ierr = k.derivatives(*sph._fortran_views(state))
    assert ierr == 0 and len(stats) == n_derivative
    state.has_derivatives = True
    out = sph.advance(state, 2)
    assert list(out) == ["steps", "rebuilds", "dt", "bonet_lok_fallbacks", "pairs", "gravity_evaluations"]
    assert set(sph.ADVANCE_STATS) <= set(out)
    state_copy = state.copy()
    dt_last, stats, ierr = k.advance(*sph._fortran_views(state_copy), state_copy.grav.T,
                                     state_copy.pot, state_copy.grav_rate.T, np.array(0, np.int32),
                                     np.array(0, np.int32), np.array(0.0), np.array(state_copy.t),
                                     1e300, 1)
    assert ierr == 0 and len(stats) == n_advance
    acc, pot, stats, seconds, ierr = k.gravity(state.x.T, state.m, state.h, 1)
    assert ierr == 0 and len(stats) == n_gravity
    assert list(sph.derivatives(state)) == list(sph.DERIVATIVE_STATS)


def test_all_material_slots_can_be_used():
    # the last slot is no longer reserved for stand-alone EoS calls
    state = lattice.sphere(200, 5e3)
    sph.configure(state.numerics, (basalt(),) * sph.MAX_MATERIALS)
    with pytest.raises(ValueError, match=f"at most {sph.MAX_MATERIALS}"):
        sph.configure(state.numerics, (basalt(),) * (sph.MAX_MATERIALS + 1))


# ----------------------------------------------------------------------------------------------
# errors returned as codes, raised as KernelError

@pytest.fixture
def entry_limit():
    """Lowers the neighbour search's entry limit to reach its error path; restores it."""
    k = sph.kernels()
    yield k.set_neighbour_entry_limit
    k.set_neighbour_entry_limit(0)
    k.invalidate_neighbours()


def test_too_many_pairs_raises_instead_of_stopping(entry_limit):
    state = lattice.sphere(300, 5e3)
    r_list = (state.numerics.kernel_support + state.numerics.skin) * state.h
    n_entries = sum(len(a) for a in sph.neighbour_lists(state.x, r_list))
    entry_limit(n_entries - 1)
    with pytest.raises(sph.KernelError, match="32-bit offsets") as err:
        sph.neighbour_lists(state.x, r_list)
    assert err.value.code == 1 and err.value.routine == "build_neighbours"
    with pytest.raises(sph.KernelError, match="derivatives: the neighbour lists"):
        sph.derivatives(state)
    entry_limit(10)                                    # its lists have no skin: fewer entries
    with pytest.raises(sph.KernelError, match="velocity_gradient"):
        sph.velocity_gradient(state)
    entry_limit(n_entries)                             # exactly enough: no error
    assert sum(len(a) for a in sph.neighbour_lists(state.x, r_list)) == n_entries


def test_a_failed_step_raises_and_the_state_says_it_is_mid_step(entry_limit):
    state = lattice.sphere(300, 5e3)
    sph.derivatives(state)
    reference = state.copy()
    sph.advance(reference, 3)
    sph.kernels().invalidate_neighbours()              # the next step rebuilds its lists
    entry_limit(10)
    with pytest.raises(sph.KernelError, match="advance: .*mid-step"):
        sph.advance(state, 3)
    assert not state.has_derivatives
    # after the limit is restored the kernels work again (no stale lists were left)
    entry_limit(0)
    fresh = lattice.sphere(300, 5e3)
    sph.derivatives(fresh)
    sph.advance(fresh, 3)
    assert np.array_equal(fresh.x, reference.x)


def test_relaxation_raises_kernel_error(entry_limit):
    entry_limit(10)
    with pytest.raises(sph.KernelError, match="relax_periodic_steps"):
        ic.relax_periodic_cube(200, 1.0e4, 1.0e3, seed=1)


def test_kernel_error_message_names_code_and_routine():
    err = sph.KernelError(2, "advance", "10 particles")
    assert isinstance(err, RuntimeError)
    assert str(err).startswith("advance: an allocation in the kernels failed")
    assert "10 particles" in str(err)
    assert "unknown error code 99" in str(sph.KernelError(99, "derivatives"))


# ----------------------------------------------------------------------------------------------
# the EoS with explicit parameters, and Eq. (12) in one place

def test_standalone_eos_leaves_the_material_table_alone():
    state = lattice.sphere(200, 5e3)
    sph.configure(state.numerics, (basalt(), softened(basalt(), 0.25)))
    before = sph.material_table()
    other = replace(basalt(), name="other", rho0=3000.0, bulk_a=5e10, rho_min_cold=1500.0)
    eos.tillotson(np.full(50, 2500.0), np.full(50, 1e5), other)
    assert sph.material_table().tobytes() == before.tobytes()


def test_eos_between_calls_does_not_change_a_run():
    a = lattice.sphere(500, 5e3, jitter=0.2)
    a.v[:] = np.random.default_rng(2).normal(0, 5, a.v.shape)
    b = a.copy()
    sph.advance(a, 4)
    sph.advance(a, 4)
    sph.advance(b, 4)
    eos.tillotson(b.rho * 0.7, b.u + 1e7, softened(basalt(), 0.1))
    sph.advance(b, 4)
    for name in ("x", "v", "rho", "u", "s", "p", "cs", "acc"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_standalone_eos_equals_the_table_eos_bit_for_bit():
    rng = np.random.default_rng(4)
    rho = rng.uniform(300.0, 3500.0, 2000)
    u = rng.uniform(0.0, 5e7, 2000)
    sph.load_material(1, basalt())
    p_table, cs_table = sph.kernels().eos(rho, u, np.ones(rho.size, dtype=np.int32))
    p, cs = eos.tillotson(rho, u, basalt())
    assert p.tobytes() == p_table.tobytes() and cs.tobytes() == cs_table.tobytes()


def test_damage_relieved_pressure_is_the_kernels_eq_12():
    state = lattice.sphere(500, 5e3, jitter=0.1)
    rng = np.random.default_rng(5)
    state.rho[:] *= 1 + rng.normal(0, 0.01, state.n)       # tension and compression
    state.dmg3[:] = rng.uniform(0, 1, state.n)
    sph.derivatives(state)
    assert (state.p_intact < 0).any() and (state.p_intact > 0).any()
    p_d = eos.damage_relieved_pressure(state.p_intact, state.dmg3)
    assert p_d.tobytes() == state.p.tobytes()
    expected = np.where(state.p_intact < 0, (1 - state.dmg3**3) * state.p_intact, state.p_intact)
    np.testing.assert_allclose(p_d, expected, rtol=1e-14, atol=0)
