"""Writes paper_steps.npz beside this file: 30 steps of the default scheme (and 10 with the bulk
sound speed in the time step) on two touching spheres of 500 particles with random velocities,
as computed by the build that imports here: every step's dt and the final state.

tests/test_time_step.py::test_default_steps_are_bit_for_bit_the_code_before_cfl_particles checks
the current build against it, bit for bit, where the build (compiler, flags, CPU:
make_paper_reference.build_signature) is the same. It was made with the code before
Numerics.cfl_particles existed (commit 7f6d7e7):
    python tests/data/make_steps_reference.py     (with that checkout's interpreter)
"""

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np

from pyexp import lattice, sph

#: the final-state fields compared, besides each step's dt
FIELDS = ("x", "v", "rho", "u", "s")
STEPS = {"longitudinal": 30, "bulk": 10}


def _signature_module():
    path = Path(__file__).with_name("make_paper_reference.py")
    spec = importlib.util.spec_from_file_location("make_paper_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_signature() -> dict:
    return _signature_module().build_signature()


def evaluate() -> dict:
    """dt of every step and the final state, per signal speed of Eq. (A.3), on one thread."""
    threads, _ = sph.thread_report()
    sph.set_threads(1)
    out = {}
    try:
        for speed, steps in STEPS.items():
            state = lattice.two_spheres_in_contact(500, radius=5e3)
            state.v[:] = np.random.default_rng(7).normal(0, 5, state.v.shape)
            state.numerics = dataclasses.replace(state.numerics, cfl_speed=speed)
            out[f"{speed}_dt"] = np.array([sph.advance(state, 1)["dt"] for _ in range(steps)])
            for field in FIELDS:
                out[f"{speed}_{field}"] = getattr(state, field).copy()
    finally:
        sph.set_threads(threads)
    return out


if __name__ == "__main__":
    _signature_module().write("paper_steps.npz", evaluate)
