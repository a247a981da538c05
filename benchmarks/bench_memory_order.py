"""The SPH derivatives and the neighbour-list build on particles in lattice, Morton and random
memory order (what the space-filling order of the lists and of the initial conditions buys).

    python benchmarks/bench_memory_order.py [--n 100000] [--threads 2]

Two touching 50 km basalt spheres as in `pyexp bench`; the same particles are permuted, and
each order is timed over 10 derivative evaluations and 5 list builds (median). Figures are
printed, never asserted.
"""

import argparse
import time

import numpy as np

from pyexp import lattice, sph
from pyexp.ic import space_filling_order
from pyexp.state import ParticleState


def permuted(state, idx):
    return ParticleState(state.x[idx], state.v[idx], state.m[idx], state.rho[idx], state.u[idx],
                         state.h, state.materials, state.s[idx], state.mat[idx], state.body[idx],
                         state.numerics)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    sph.set_threads(args.threads)
    base = lattice.two_spheres_in_contact(args.n, radius=50e3, jitter=0.2, seed=0)
    base.v[:, 0] = np.where(base.body == 0, 50.0, -50.0)
    orders = {"lattice": np.arange(base.n), "morton": space_filling_order(base.x),
              "random": np.random.default_rng(1).permutation(base.n)}
    r_list = (base.numerics.kernel_support + base.numerics.skin) * base.h
    print(f"N = {base.n}, {args.threads} threads: seconds per derivative evaluation (lists "
          "built) and per list build")
    for name, idx in orders.items():
        state = permuted(base, idx)
        sph.kernels().invalidate_neighbours()
        sph.derivatives(state)
        times = []
        for _ in range(10):
            t0 = time.perf_counter()
            sph.derivatives(state)
            times.append(time.perf_counter() - t0)
        x = np.ascontiguousarray(state.x)
        builds = []
        for _ in range(5):
            t0 = time.perf_counter()
            _, ierr = sph.kernels().build_neighbours(x.T, r_list)
            builds.append(time.perf_counter() - t0)
            if ierr != 0:                       # the timing of a failed build means nothing
                raise sph.KernelError(int(ierr), "build_neighbours", f"{name} order")
        sph.kernels().invalidate_neighbours()
        print(f"  {name:>8}: derivatives {np.median(times):.4f} s, list build {np.median(builds):.3f} s")


if __name__ == "__main__":
    main()
