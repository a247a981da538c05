"""The Python/Fortran boundary: threads, no hidden copies, thread-count independence."""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from pyexp import lattice, sph
from pyexp.state import ParticleState


def test_extension_runs_multithreaded_with_omp_num_threads_2():
    code = "from pyexp import sph; print(*sph.thread_report())"
    env = dict(os.environ, OMP_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd="/")
    max_threads, team = map(int, out.stdout.split())
    assert max_threads == 2 and team == 2


@pytest.fixture
def restore_threads():
    max_threads, _ = sph.thread_report()
    yield
    sph.set_threads(max_threads)


def test_state_updated_in_place_without_copies(capfd):
    state = lattice.sphere(1000, 5e3, jitter=0.2)
    state.v[:] = np.random.default_rng(1).normal(0, 1, state.v.shape)
    x_view = state.x[:3]                              # a view into the state's buffer
    before = x_view.copy()
    sph.derivatives(state)
    sph.advance(state, 2)
    sph.velocity_gradient(state)
    from pyexp.eos import tillotson
    tillotson(state.rho, state.u, state.materials[0])
    assert not np.array_equal(x_view, before)         # Fortran wrote into our own buffer
    captured = capfd.readouterr()
    assert "copied" not in captured.err.lower()


def test_wrong_layout_is_refused_not_copied():
    state = lattice.sphere(200, 5e3)
    fortran_ordered = np.asfortranarray(state.x)
    with pytest.raises(ValueError):
        state.x = fortran_ordered
        state.validate()
    # the raw kernel refuses a C-ordered (3, N) view for an intent(inout) argument too
    state = lattice.sphere(200, 5e3)
    k = sph.kernels()
    args = list(sph._fortran_views(state))
    args[0] = np.ascontiguousarray(state.x.T)   # C-ordered (3, N): would need a copy
    with pytest.raises(Exception):
        k.derivatives(*args)


def test_copy_reporting_is_active(capfd):
    # an intent(in) float32 argument must be converted: the build reports such copies
    sph.kernel_values(np.linspace(0, 1, 2000).astype(np.float32).astype(np.float64), 1.0)
    k = sph.kernels()
    k.kernel_values(np.linspace(0, 1, 2000, dtype=np.float32), 1.0)
    captured = capfd.readouterr()
    assert "copied" in captured.err.lower()


@pytest.mark.parametrize("options", [{}, {"stress_force": "corrected"},
                                     {"cfl_particles": "interacting"}], ids=str)
def test_results_independent_of_thread_count(restore_threads, options):
    # each particle's sums are its own, in list order, so two threads give the bits of one; the
    # opt-in stress force (a second pass over the lists) and time-step rule included
    state = lattice.two_spheres_in_contact(4000, radius=5e3)
    state.v[:] = np.random.default_rng(7).normal(0, 5, state.v.shape)
    state.numerics = dataclasses.replace(state.numerics, **options)
    a, b = state.copy(), state.copy()
    sph.set_threads(1)
    sph.advance(a, 5)
    sph.set_threads(2)
    sph.advance(b, 5)
    for name in ("x", "v", "rho", "u", "s"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
