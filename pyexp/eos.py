"""Tillotson equation of state on numpy arrays (the Fortran ``eos_tillotson`` module).

``tillotson(rho, u, material) -> (p, cs)``: pressure (Pa) and bulk sound speed (m/s) for
density rho (kg/m^3) and specific internal energy u (J/kg). Formulas, regimes and the treatment of
the cold expanded state are documented in ``fortran/eos_tillotson.f90``.
``damage_relieved_pressure(p, dmg3) -> p_d``: Eq. (12), the same Fortran function the SPH
pressures use (``fortran/damage.f90``).

The material's parameters are passed to the kernel with each call (``api.eos_parameters``):
nothing is written into the Fortran material table, so an evaluation between (or beside) the
calls of a run leaves the run's materials as they were.
"""

from __future__ import annotations

import numpy as np

from .materials import Material

__all__ = ["tillotson", "damage_relieved_pressure"]


def tillotson(rho, u, material: Material):
    """Pressure (Pa) and bulk sound speed (m/s) of ``material`` at density ``rho`` (kg/m^3) and
    specific internal energy ``u`` (J/kg); array-like inputs are broadcast together."""
    from . import sph

    rho_a, u_a = np.broadcast_arrays(np.asarray(rho, dtype=np.float64), np.asarray(u, dtype=np.float64))
    if np.any(~np.isfinite(rho_a)) or np.any(rho_a <= 0):
        bad = rho_a[~(np.isfinite(rho_a) & (rho_a > 0))].flat[0]
        raise ValueError(f"tillotson: density must be finite and > 0 kg/m^3, got {bad}")
    if np.any(~np.isfinite(u_a)):
        raise ValueError(f"tillotson: internal energy must be finite, got {u_a[~np.isfinite(u_a)].flat[0]}")
    shape = rho_a.shape
    rho_f = np.ascontiguousarray(rho_a.ravel())
    u_f = np.ascontiguousarray(u_a.ravel())
    p, cs = sph.kernels().eos_parameters(rho_f, u_f, *material.tillotson_parameters())
    return p.reshape(shape), cs.reshape(shape)


def damage_relieved_pressure(p, dmg3):
    """Eq. (12): (1 - D) p where p < 0, p elsewhere, for pressures ``p`` (Pa) and the integrated
    damage ``dmg3`` = D^(1/3) (``ParticleState.dmg3``), broadcast together: the numbers of the
    SPH kernels, bit for bit (D is formed inside the Fortran expression, ``fortran/damage.f90``)."""
    from . import sph

    p_a, d_a = np.broadcast_arrays(np.asarray(p, dtype=np.float64), np.asarray(dmg3, dtype=np.float64))
    shape = p_a.shape
    p_d = sph.kernels().relieved_pressure(np.ascontiguousarray(p_a.ravel()),
                                          np.ascontiguousarray(d_a.ravel()))
    return p_d.reshape(shape)
