"""Self-gravity with the kernel softening of Eq. (7) (the Fortran ``gravity_tree`` module).

- ``accelerations(x, m, h, theta=0.5)``: Barnes-Hut tree with quadrupoles, (N, 3) in m/s^2;
- ``direct(x, m, h)``: O(N^2) direct summation with the same (exact) softening, the reference;
- ``potentials`` / ``potential_energy``: the matching potentials (J/kg) and energy (J);
- ``softening(q)``: f(q)/q^3 and P(q) of the header of ``fortran/gravity_tree.f90``.
Positions (N, 3) in m, masses (N,) in kg, h the (constant) smoothing length in m.
"""

from __future__ import annotations

import numpy as np

from . import sph

__all__ = ["accelerations", "direct", "tree", "potential_energy", "softening"]


def _inputs(x, m, h):
    x = np.ascontiguousarray(x, dtype=np.float64)
    m = np.ascontiguousarray(m, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    if m.shape != (x.shape[0],):
        raise ValueError(f"masses must have shape ({x.shape[0]},), got {m.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions must be finite")
    if np.any(m <= 0):
        raise ValueError(f"masses must be > 0 kg, got {m.min()}")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"smoothing length h = {h} m must be finite and > 0")
    return x, m, float(h)


def tree(x, m, h, theta: float = 0.5, leaf_size: int = 16, kernel_support: float = 3.0):
    """Tree gravity: (acceleration (N, 3) m/s^2, potential (N,) J/kg, statistics dict)."""
    x, m, h = _inputs(x, m, h)
    if not 0.0 <= theta <= 1.2:
        raise ValueError(f"opening angle theta = {theta} must be in [0, 1.2]")
    k = sph.kernels()
    k.set_kernel_support(kernel_support)
    k.set_gravity(0, float(theta), int(leaf_size), 1, 1, 1.0)
    acc, pot, stats, seconds, ierr = k.gravity(x.T, m, h, 1)
    sph._raise_on_error(ierr, "gravity", f"{x.shape[0]} particles")
    info = sph._named(sph.GRAVITY_STATS, stats)
    info.update(build_seconds=float(seconds[0]), walk_seconds=float(seconds[1]))
    return np.ascontiguousarray(acc.T), pot, info


def accelerations(x, m, h, theta: float = 0.5, leaf_size: int = 16, kernel_support: float = 3.0):
    """Tree gravitational accelerations (N, 3) in m/s^2 with the softening of Eq. (7)."""
    return tree(x, m, h, theta, leaf_size, kernel_support)[0]


def direct(x, m, h, kernel_support: float = 3.0):
    """O(N^2) reference: (acceleration (N, 3) m/s^2, potential (N,) J/kg), exact softening."""
    x, m, h = _inputs(x, m, h)
    k = sph.kernels()
    k.set_kernel_support(kernel_support)
    acc, pot, _, _, ierr = k.gravity(x.T, m, h, 0)
    sph._raise_on_error(ierr, "gravity", f"{x.shape[0]} particles")
    return np.ascontiguousarray(acc.T), pot


def potential_energy(x, m, h, theta: float = 0.5) -> float:
    """Gravitational potential energy 1/2 sum m_i phi_i (J) by the tree."""
    _, pot, _ = tree(x, m, h, theta)
    return 0.5 * float(np.sum(np.asarray(m) * pot))


def softening(q, kernel_support: float = 3.0):
    """(f(q)/q^3, P(q)) at q = r/h: the pair force is -G m f(q)/q^3 (x_i - x_j)/h^3 and the
    potential -G m P(q)/h."""
    q = np.ascontiguousarray(np.atleast_1d(q), dtype=np.float64)
    k = sph.kernels()
    k.set_kernel_support(float(kernel_support))
    return k.gravity_softening_values(q)
