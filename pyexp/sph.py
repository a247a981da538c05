"""The SPH solver: numerical parameters, and calls that advance a :class:`ParticleState`.

The state's arrays are handed to the Fortran kernels (``pyexp._kernels``) without copies: each
(N, 3) C-ordered array is seen by Fortran as (3, N). One call advances many steps.

The boundary with the extension (``fortran/api.f90``):

- a kernel that cannot go on returns an error code (``fortran/errors.f90``) and the call raises
  :class:`KernelError` with the code's message; no kernel stops the interpreter;
- what this module mirrors of the extension (``MAX_MATERIALS``, the timer slots ``PHASES`` and
  the names of the statistics arrays ``DERIVATIVE_STATS``, ``ADVANCE_STATS``, ``GRAVITY_STATS``,
  the error messages) is checked against the extension's own values when it is loaded
  (:func:`check_layout`), so a mismatch is an error at import, not a wrong number later.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from .materials import Material

__all__ = ["Numerics", "KernelError", "kernels", "check_layout", "set_threads", "thread_report",
           "load_material", "material_table", "configure", "derivatives", "advance", "velocity_gradient",
           "neighbour_lists", "kernel_values", "phase_seconds", "clear_phase_seconds"]

#: material slots of the Fortran table (eos_tillotson's max_materials)
MAX_MATERIALS = 8

#: the phases timed by fortran/timers.f90, in its slot order (its timer_names)
PHASES = ("neighbours", "sph_setup", "sph_pairs", "damage", "plasticity", "integration",
          "gravity_build", "gravity_walk")

#: the values of Numerics.stress_force (the default first)
STRESS_FORCES = ("paper", "corrected")

#: the values of Numerics.cfl_particles (the default first)
CFL_PARTICLES = ("all", "interacting")

#: the statistics arrays of api.f90's derivatives, advance and gravity, by position
DERIVATIVE_STATS = ("bonet_lok_fallbacks", "pairs", "rebuilt")
ADVANCE_STATS = ("steps", "rebuilds", "bonet_lok_fallbacks", "pairs", "gravity_evaluations")
GRAVITY_STATS = ("nodes", "leaves", "particle_particle", "particle_node")

#: the messages of the error codes of fortran/errors.f90 (code 0 is no error)
ERROR_MESSAGES = {
    1: "the neighbour lists would hold more entries than their 32-bit offsets address "
       "(2**31 - 2): too many particles or too large a kernel support or skin for one process; "
       "lower Numerics.kernel_support or Numerics.skin, or use fewer particles",
    2: "an allocation in the kernels failed (out of memory): use fewer particles or a machine "
       "with more memory",
}


class KernelError(RuntimeError):
    """A Fortran kernel returned an error code (``fortran/errors.f90``); ``code`` is the code,
    ``routine`` the entry point that returned it."""

    def __init__(self, code: int, routine: str, detail: str = ""):
        self.code = int(code)
        self.routine = routine
        message = ERROR_MESSAGES.get(self.code, f"unknown error code {self.code} (the extension is "
                                                "newer than pyexp.sph: rebuild or update)")
        super().__init__(f"{routine}: {message}" + (f" ({detail})" if detail else ""))


def _raise_on_error(ierr, routine: str, detail: str = "") -> None:
    if int(ierr) != 0:
        raise KernelError(int(ierr), routine, detail)


def _named(names, values) -> dict:
    """The statistics array ``values`` as a dict by ``names`` (its positions, api.f90)."""
    if len(values) != len(names):
        raise RuntimeError(f"the kernels returned {len(values)} statistics where pyexp.sph names "
                           f"{len(names)} ({names}): rebuild the extension")
    return {name: int(v) for name, v in zip(names, values)}


@dataclass(frozen=True)
class Numerics:
    """Numerical parameters of the SPH scheme (dimensionless unless stated).

    - ``alpha_vis``, ``beta_vis``: Monaghan artificial viscosity, Eq. (6) of Sugiura et al. 2018
      (1.0 and 2.0 in the paper).
    - ``eps_vis``: the 0.01 in the denominator r^2 + 0.01 h^2 of Eq. (6).
    - ``c_cfl``: Courant number of Eq. (A.3), applied with the signal speed ``cfl_speed``. 0.55
      with the P-wave speed (= 0.38 with the bulk speed); the paper's 0.5 with the bulk speed
      is 0.73 with the P-wave speed, past the scheme's stability limit of ~0.7 (below). 0.6
      changed c/a of the 200 m/s, 15 deg collision by 0.023 (more than the project's 0.02 for a
      speed change), 0.55 by 0.003 (docs/performance.md).
    - ``cfl_speed``: the signal speed of Eq. (A.3): ``"longitudinal"`` (default),
      sqrt(c_s^2 + 4/3 mu / rho), the P-wave speed of the solid, or ``"bulk"``, the bulk sound
      speed c_s as the paper writes it. Only the Courant number measured with the P-wave speed,
      C_L = c_cfl c_L / c, decides the stability: the predictor-corrector takes each step's
      derivatives at the predicted state, which amplifies every undamped elastic oscillation
      (|lambda|^2 = 1 + (omega dt)^4 / 2), the artificial viscosity damps them, and the balance
      breaks at C_L ~ 0.70 (breathing basalt sphere, 8000 particles; ~0.71 at 2000). 0.55 keeps
      21 % below it; the three-collision outcome check is in docs/performance.md ("The time
      step"; ``pyexp.verification.cfl_stability_study``, ``pyexp verify --only cfl_margin``).
    - ``cfl_particles``: which particles enter the minimum of Eq. (A.3). ``"all"`` (default): every
      particle, as the paper writes it. ``"interacting"`` (opt-in): those with another particle
      within the kernel's support now (``fortran/integrator.f90``; found in the Verlet lists,
      made valid at each step's start, so restarts take the same steps). A particle without one feels
      gravity alone, its density, energy and stress are frozen, and so its signal speed limits
      nothing; but a particle that flies off keeps the density it left with (the continuity
      equation), and c_L grows as rho^(-1/2): in the 200 m/s, 15 deg collision of 1e5
      particles, one escaped particle at rho = 45 kg/m^3 held the step at 0.092 s from 9.3e3 s
      on, where the particles with neighbours allowed 0.24 s. A particle that comes within the
      kernel's support during a step whose dt left it out is counted from the next step on.
      If no particle has a neighbour, all are counted.
    - ``dt_max``: upper bound of the time step in s (0 = none).
    - ``kernel_support``: truncation radius of the Gaussian kernel in units of h (3, DESIGN.md).
    - ``skin``: Verlet-list skin in units of h; lists are rebuilt once the two largest
      displacements since the build (or about the particles' common drift) add up to more than
      the skin (module neighbours; a cost trade-off, no effect on results:
      tests/test_neighbours.py). 0.25:
      the lists' entries are 570 -> 545 bytes per particle against 0.3, which keeps a
      1e6-particle run under 1.5 kB per particle, for ~1.2 times as many rebuilds.
    - ``bonet_lok``: use the Bonet & Lok (1999) correction of Eq. (11) (True, the paper); False
      uses the uncorrected SPH gradient everywhere (for comparisons).
    - ``bl_max_condition``: largest Frobenius condition number of the Bonet & Lok (1999)
      correction matrix that is inverted; beyond it the uncorrected gradient is used (L = I).
    - ``h_factor``: smoothing length in units of the initial mean particle spacing (1.0). The
      Gaussian pair force peaks at r = h / sqrt(2), so shocks compressing beyond
      rho/rho0 = sqrt(2) / h_factor let particles interpenetrate (``pyexp.simulation.
      numerical_warnings``; 0.7 holds a 5 km/s planar shock in basalt).
    - ``self_gravity``: include the kernel-softened self-gravity of Eq. (7) (tree code).
    - ``gravity_theta``: tree opening angle (0.5); ``gravity_leaf_size``: particles per leaf and
      walk group (16).
    - ``gravity_every``: SPH steps per gravity evaluation (extrapolated linearly in between) (1 = every step,
      as the paper; 0 = chosen per block by the accuracy control below).
    - ``gravity_eta``, ``gravity_max_every``: accuracy control of the sub-cycling: a block of k
      steps lasts at most gravity_eta sqrt(h / max|g|) and at most gravity_max_every steps
      (see ``fortran/integrator.f90``). 0.1 and 100: on three collisions of 2000 particles to
      2e4 s (200 m/s 15 deg, 100 m/s 15 deg, 300 m/s 30 deg), M_lr / M_target, b/a and c/a moved
      against gravity every step by at most 0.005, 0.0007 and 0.016 at eta = 0.1, and by
      0.007, 0.002 and 0.033 at 0.05 (the 300 m/s, 30 deg outcome scatters by a few 0.01 under
      any perturbation); the energy and angular-momentum drifts, set by the SPH terms, did not
      grow (``pyexp.verification.gravity_eta_study``, with gravity_max_every raised to 500 so
      that eta alone set k; docs/performance.md).
    - ``fracture``: grow damage from the state's flaws (Benz & Asphaug 1995; a state without
      flaws never damages); ``crack_size_factor``: R_s / h, the size over which a crack grows;
      ``damage_flaw_exponent``: a in d(D^(1/3))/dt = n_act^a c_g / R_s. 1/3 (default): the
      crack volumes of a particle's active flaws add, which reproduces the Grady & Kipp (1980)
      rate dependence sigma_f ~ rate^(3/(m+3)); 1: their growth rates add (miluphcuda's
      reading of Benz & Asphaug 1995), giving rate^(1/(m+1)). See ``fortran/damage.f90``.
    - ``external_acceleration``: a uniform field (m/s^2, 3 components) on all particles that are
      not fixed (``ParticleState.fixed``), for laboratory-like verification problems.
    - ``plasticity``: the yield of intact rock (``fortran/plasticity.f90``); False for elastic
      verification problems. Damaged rock is limited to its friction, and its deviatoric stress
      reduced by damage, either way.
    - ``pair_precision``: the arithmetic of the SPH pair loop (``fortran/sph_pair_sums.inc``):
      ``"double"`` (default) or ``"single"``. Single (opt-in, experimental): each pair's terms
      are computed in 32-bit floats from a 32-bit copy of the neighbours' velocity, volume,
      density, sound speed, p / rho^2 and S / rho^2, with the separation x_i - x_j formed in
      double from the double positions and then rounded, and the 19 sums over the neighbours
      are accumulated in single too; everything else (EoS, Bonet-Lok inverse, Hooke's law,
      gravity, the integration) stays double. acc, drho, du and ds then differ from double by
      ~2e-7 of their largest values (random cube), the total pair force is no longer zero to
      1e-16 but to ~3e-9 of sum |m a| (each pair's force is rounded differently on its two
      sides), and results are no longer comparable bit for bit with double runs (they stay
      independent of the thread count). Costs 64 bytes per particle for the 32-bit copy.
      Measured at N = 1e5 on two threads: the derivatives 0.83 and a step 0.90 of the time of
      double (docs/performance.md). Accumulating in double was slower than double itself.
    - ``stress_force``: the deviatoric part of the momentum equation (``fortran/sph_solid.f90``,
      whose header derives both properties below). ``"paper"`` (default): Eq. (2) of Sugiura et
      al. 2018 as written, m_j (S_i / rho_i^2 + S_j / rho_j^2) . grad_i W_ij, which is not central
      for an anisotropic stress and so conserves angular momentum only to the discretisation
      error. ``"corrected"`` (opt-in): the volume form with the Bonet-Lok-corrected gradient
      (Bonet & Lok 1999, Comput. Methods Appl. Mech. Engrg. 174, 223),
      (1/rho_i) sum_j V_j (S_i L_i + S_j L_j) . grad_i W_ij, V_j = m_j / rho_j, with the heating
      (1/rho_i) S_i : (A_i L_i) from the corrected velocity gradient of Eq. (11). It conserves
      linear and angular momentum and exchanges kinetic and internal energy exactly (to
      round-off, for any densities), except the torque of particles where L_i falls back to the
      identity (``bl_max_condition``; with ``bonet_lok=False`` everywhere). Pressure and
      artificial viscosity stay as in Eq. (2). It needs L_j of every neighbour, so the kernels
      run a second pass over the lists, and it has a double-precision loop only
      (``pair_precision`` must be ``"double"``). Measured (one thread, on a host shared with
      another job): continuing the 75 m/s, 15 deg and 100 m/s, 10 deg remnants of the atlas
      (2000 particles, t = 1e5 s) for 2000 steps, |Delta L| / |L| per 1e4 s fell from 0.025 and
      0.026 to 0.0017 (0.0008 with gravity every step: the rest is the tree's and the
      integrator's); b/a and c/a moved by < 3e-5 either way. The 200 m/s, 15 deg collision of
      2000 particles to 2e4 s lost 2.9 % of its |L| with "paper" and 0.09 % with "corrected",
      and ended at M_lr / M_target, b/a, c/a = 1.908, 0.243, 0.180 against 1.890, 0.226,
      0.152. Cost: the derivatives 1.5-2.3 times "paper" (2000-50000 particles), a step ~1.4
      times. Stability: L_i reaches eigenvalues 2-3 in the outer shell of a body, where the
      force now carries it too (S_j L_j), and the breathing elastic sphere (no strength limit,
      no damage) stays stable only up to c_cfl ~ 0.5 (12 periods, 2000 and 8000 particles;
      0.70 for "paper"): the default 0.55 grows a surface mode there, so elastic problems need
      c_cfl <= 0.45 with it. (The collision above, with yield and damage, ran at 0.55 and its
      energy error was 0.07 % of the impact energy against 0.8 % with "paper".)
    """

    alpha_vis: float = 1.0
    beta_vis: float = 2.0
    eps_vis: float = 0.01
    c_cfl: float = 0.55
    cfl_speed: str = "longitudinal"
    cfl_particles: str = "all"
    dt_max: float = 0.0
    kernel_support: float = 3.0
    skin: float = 0.25
    bonet_lok: bool = True
    bl_max_condition: float = 100.0
    h_factor: float = 1.0
    self_gravity: bool = True
    gravity_theta: float = 0.5
    gravity_leaf_size: int = 16
    gravity_every: int = 0
    gravity_eta: float = 0.1
    gravity_max_every: int = 100
    fracture: bool = True
    crack_size_factor: float = 1.0
    damage_flaw_exponent: float = 1.0 / 3.0
    plasticity: bool = True
    external_acceleration: tuple = (0.0, 0.0, 0.0)
    pair_precision: str = "double"
    stress_force: str = "paper"

    def __post_init__(self):
        if self.cfl_speed not in ("longitudinal", "bulk"):
            raise ValueError(f"Numerics.cfl_speed = {self.cfl_speed!r} must be 'longitudinal' or 'bulk'")
        if self.cfl_particles not in CFL_PARTICLES:
            raise ValueError(f"Numerics.cfl_particles = {self.cfl_particles!r} must be one of "
                             + ", ".join(repr(s) for s in CFL_PARTICLES))
        if self.pair_precision not in ("double", "single"):
            raise ValueError(f"Numerics.pair_precision = {self.pair_precision!r} must be 'double' or "
                             "'single'")
        if self.stress_force not in STRESS_FORCES:
            raise ValueError(f"Numerics.stress_force = {self.stress_force!r} must be one of "
                             + ", ".join(repr(s) for s in STRESS_FORCES))
        if self.stress_force == "corrected" and self.pair_precision != "double":
            raise ValueError("Numerics.stress_force = 'corrected' has a double-precision pair loop "
                             f"only: Numerics.pair_precision = {self.pair_precision!r} must be "
                             "'double' with it")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (str, tuple)):
                continue
            if not math.isfinite(value):
                raise ValueError(f"Numerics.{f.name} = {value} is not finite")
        for name in ("alpha_vis", "beta_vis", "dt_max", "skin"):
            if getattr(self, name) < 0:
                raise ValueError(f"Numerics.{name} = {getattr(self, name)} must be >= 0")
        for name in ("eps_vis", "c_cfl", "h_factor"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Numerics.{name} = {getattr(self, name)} must be > 0")
        if not 1.5 <= self.kernel_support <= 6.0:
            raise ValueError(f"Numerics.kernel_support = {self.kernel_support} must be in [1.5, 6] (units of h)")
        if not 0.0 <= self.gravity_theta <= 1.2:
            raise ValueError(f"Numerics.gravity_theta = {self.gravity_theta} must be in [0, 1.2]")
        for name in ("gravity_leaf_size", "gravity_max_every"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ValueError(f"Numerics.{name} = {getattr(self, name)} must be an integer >= 1")
        if int(self.gravity_every) != self.gravity_every or self.gravity_every < 0:
            raise ValueError(f"Numerics.gravity_every = {self.gravity_every} must be an integer >= 0 "
                             "(0 = automatic)")
        if len(self.external_acceleration) != 3 or not all(
                math.isfinite(float(c)) for c in self.external_acceleration):
            raise ValueError(f"Numerics.external_acceleration = {self.external_acceleration} must be "
                             "three finite components (m/s^2)")
        if not self.crack_size_factor > 0:
            raise ValueError(f"Numerics.crack_size_factor = {self.crack_size_factor} must be > 0")
        if not 0.0 < self.damage_flaw_exponent <= 1.0:
            raise ValueError(f"Numerics.damage_flaw_exponent = {self.damage_flaw_exponent} must be in (0, 1]")
        if not self.gravity_eta > 0:
            raise ValueError(f"Numerics.gravity_eta = {self.gravity_eta} must be > 0")
        if self.bl_max_condition < 3.0:
            raise ValueError(f"Numerics.bl_max_condition = {self.bl_max_condition} must be >= 3 "
                             "(the condition number of the identity)")


#: Numerics fields added after run ids existed, with the default that leaves them out of the ids
LATER_FIELD_DEFAULTS = {"pair_precision": "double", "stress_force": STRESS_FORCES[0],
                        "cfl_particles": CFL_PARTICLES[0]}


def identity_fields(numerics: Numerics) -> dict:
    """The fields of ``numerics`` that identify what is computed (run ids, cache keys): all of
    them, less those added later (``pair_precision``, ``stress_force``, ``cfl_particles``) when
    at their defaults, so that the ids and keys made before those fields existed stay what they
    were."""
    out = asdict(numerics)
    for name, default in LATER_FIELD_DEFAULTS.items():
        if out.get(name) == default:
            del out[name]
    return out


_kernels_module = None


def kernels():
    """The compiled extension ``pyexp._kernels``'s ``api`` module."""
    global _kernels_module
    if _kernels_module is None:
        try:
            from . import _kernels  # noqa: PLC0415  (imported lazily: the package imports cheaply)
        except ImportError as exc:
            import pyexp

            raise ImportError(
                f"the compiled kernels pyexp._kernels are missing from {pyexp.__path__[0]}: this is "
                "probably the source tree shadowing the installed package (run from another "
                "directory, or use .venv/bin/pyexp), or the package is not built yet (make test "
                "builds it)") from exc
        check_layout(_kernels.api)
        _kernels_module = _kernels.api
    return _kernels_module


def _phase_names(api) -> tuple:
    n_timers = int(api.kernel_layout()[1])
    return tuple(bytes(int(c) for c in api.phase_name(slot)).decode("ascii").rstrip()
                 for slot in range(1, n_timers + 1))


def check_layout(api) -> None:
    """Checks this module's mirrors of the extension against it (``api.kernel_layout`` and the
    timer names of ``fortran/timers.f90``); raises ImportError on a mismatch."""
    (n_materials, _, n_derivative, n_advance, n_gravity, n_errors,
     _) = (int(v) for v in api.kernel_layout())
    problems = []
    if n_materials != MAX_MATERIALS:
        problems.append(f"material slots: extension {n_materials}, pyexp.sph.MAX_MATERIALS {MAX_MATERIALS}")
    names = _phase_names(api)
    if names != PHASES:
        problems.append(f"timer slots: extension {names}, pyexp.sph.PHASES {PHASES}")
    for what, n, table in (("derivatives", n_derivative, DERIVATIVE_STATS),
                           ("advance", n_advance, ADVANCE_STATS),
                           ("gravity", n_gravity, GRAVITY_STATS)):
        if n != len(table):
            problems.append(f"{what} statistics: extension {n}, pyexp.sph names {len(table)}")
    if sorted(ERROR_MESSAGES) != list(range(1, n_errors + 1)):
        problems.append(f"error codes: extension 1..{n_errors}, pyexp.sph.ERROR_MESSAGES "
                        f"{sorted(ERROR_MESSAGES)}")
    if problems:
        raise ImportError("pyexp._kernels does not match pyexp.sph (rebuild the extension, or "
                          "update the mirror in pyexp/sph.py): " + "; ".join(problems))


def set_threads(n: int) -> None:
    """Sets the number of OpenMP threads used by the kernels."""
    if int(n) < 1:
        raise ValueError(f"threads = {n} must be >= 1")
    kernels().set_threads(int(n))


def thread_report() -> tuple[int, int]:
    """(OpenMP max threads, threads actually running inside a parallel region of the kernels)."""
    max_threads, team = kernels().thread_report()
    return int(max_threads), int(team)


def load_material(slot: int, material: Material) -> None:
    """Loads ``material`` into the Fortran material table at 1-based ``slot``."""
    if not 1 <= slot <= MAX_MATERIALS:
        raise ValueError(f"material slot {slot} must be in 1..{MAX_MATERIALS}")
    kernels().set_material(slot, *material.tillotson_parameters())


def material_table() -> np.ndarray:
    """The Fortran EoS material table as loaded: (MAX_MATERIALS, 13), one row per slot in the
    order of ``fortran/eos_tillotson.f90``'s tillotson_material (its sound-speed floor in m/s)."""
    k = kernels()
    return np.array([k.material_values(slot) for slot in range(1, MAX_MATERIALS + 1)])


def configure(numerics: Numerics, materials) -> None:
    """Loads the numerical parameters and the state's materials (slot k + 1 for materials[k])."""
    if len(materials) > MAX_MATERIALS:
        raise ValueError(f"{len(materials)} materials given; at most {MAX_MATERIALS} are supported")
    k = kernels()
    k.set_kernel_support(numerics.kernel_support)
    k.set_numerics(numerics.alpha_vis, numerics.beta_vis, numerics.eps_vis,
                   numerics.bl_max_condition if numerics.bonet_lok else 0.0,
                   numerics.c_cfl, numerics.dt_max, numerics.skin,
                   int(numerics.cfl_speed == "longitudinal"),
                   int(numerics.pair_precision == "single"),
                   int(numerics.stress_force == "corrected"),
                   int(numerics.cfl_particles == "interacting"))
    k.set_gravity(int(bool(numerics.self_gravity)), numerics.gravity_theta,
                  int(numerics.gravity_leaf_size), int(numerics.gravity_every),
                  int(numerics.gravity_max_every), numerics.gravity_eta)
    for slot, material in enumerate(materials, start=1):
        load_material(slot, material)
        k.set_strength(slot, material.cohesion, material.intact_friction,
                       material.yield_limit if numerics.plasticity else 0.0, material.damaged_friction)
        k.set_fracture(slot, material.crack_speed_fraction, numerics.crack_size_factor,
                       numerics.damage_flaw_exponent)


_NO_FLAWS_EPS = np.zeros(1)


def _fortran_views(state, numerics=None):
    numerics = numerics or state.numerics
    g_ext = np.array(numerics.external_acceleration, dtype=np.float64)
    if state.fixed is not None and state.fixed.any():
        kernels().set_boundary(state.fixed, g_ext)
    else:
        kernels().set_boundary(np.zeros(0, dtype=np.int32), g_ext)
    if numerics.fracture and state.flaws is not None:
        start, eps = state._flaw_start_1based, state.flaws.thresholds
    else:
        start, eps = state._no_flaw_start, _NO_FLAWS_EPS
    return (state.x.T, state.v.T, state.m, state.rho, state.u, state.s.T, state.mat, state.h,
            state.dmg3, start, eps, state.p, state.p_intact, state.damage_bound, state.cs,
            state.acc.T, state.drho, state.du, state.ds.T, state.ddmg3)


def derivatives(state, numerics: Numerics | None = None) -> dict:
    """Computes the time derivatives of ``state`` in place (acc, drho, du, ds, p, cs)."""
    state.validate()
    configure(numerics or state.numerics, state.materials)
    stats, ierr = kernels().derivatives(*_fortran_views(state, numerics))
    _raise_on_error(ierr, "derivatives", f"{state.n} particles")
    state.has_derivatives = True
    out = _named(DERIVATIVE_STATS, stats)
    out["rebuilt"] = bool(out["rebuilt"])
    return out


def advance(state, max_steps: int, t_stop: float = math.inf, numerics: Numerics | None = None) -> dict:
    """Advances ``state`` in place by at most ``max_steps`` steps or until ``state.t == t_stop``.

    ``state.acc`` holds the SPH acceleration, ``state.grav`` and ``state.pot`` the self-gravity
    and its potential of the last tree evaluation, ``state.gravity_age`` steps and
    ``state.gravity_elapsed`` s ago, ``state.grav_rate`` its rate of change (when
    ``numerics.self_gravity``; dv/dt = acc + grav + grav_rate * elapsed).
    Returns statistics of the call: steps done, neighbour-list rebuilds, last dt (s), the
    Bonet-Lok fallback count, the number of interacting pairs in the last step and the number
    of gravity evaluations. Raises :class:`KernelError` if a kernel fails; the state is then
    left in the middle of a step and is not to be continued.
    """
    if int(max_steps) < 0:
        raise ValueError(f"max_steps = {max_steps} must be >= 0")
    if not t_stop > state.t:
        raise ValueError(f"t_stop = {t_stop} s must be later than the state's time {state.t} s")
    numerics = numerics or state.numerics
    if not state.has_derivatives:
        derivatives(state, numerics)
    else:
        state.validate()
        configure(numerics, state.materials)
    t = np.array(state.t, dtype=np.float64)
    have_gravity = np.array(int(state.has_gravity and numerics.self_gravity), dtype=np.int32)
    age = np.array(state.gravity_age, dtype=np.int32)
    elapsed = np.array(state.gravity_elapsed, dtype=np.float64)
    dt_last, stats, ierr = kernels().advance(*_fortran_views(state, numerics), state.grav.T,
                                             state.pot, state.grav_rate.T, have_gravity, age,
                                             elapsed, t, min(t_stop, 1e300), int(max_steps))
    state.gravity_age = int(age)
    state.gravity_elapsed = float(elapsed)
    state.t = float(t)
    out = _named(ADVANCE_STATS, stats)
    state.steps += out["steps"]
    state.has_gravity = bool(numerics.self_gravity)
    if int(ierr) != 0:
        state.has_derivatives = False
        raise KernelError(int(ierr), "advance", f"{state.n} particles, after {out['steps']} "
                          f"complete steps, at t = {state.t} s; the state is mid-step")
    return {"steps": out["steps"], "rebuilds": out["rebuilds"], "dt": float(dt_last),
            "bonet_lok_fallbacks": out["bonet_lok_fallbacks"], "pairs": out["pairs"],
            "gravity_evaluations": out["gravity_evaluations"]}


def velocity_gradient(state, numerics: Numerics | None = None):
    """The Bonet-Lok corrected velocity gradient, (N, 3, 3) with [i, a, b] = dv^a/dx^b (1/s),
    and the number of particles that fell back to the uncorrected gradient."""
    state.validate()
    configure(numerics or state.numerics, state.materials)
    v = state
    gradv, n_fallback, ierr = kernels().velocity_gradient(v.x.T, v.v.T, v.m, v.rho, v.u, v.s.T,
                                                          v.mat, v.h)
    _raise_on_error(ierr, "velocity_gradient", f"{state.n} particles")
    return np.transpose(gradv, (2, 0, 1)).copy(), int(n_fallback)


def neighbour_lists(x, r_list: float):
    """Verlet lists of all pairs closer than ``r_list`` (m) from the Fortran neighbour search:
    a list (one numpy array of 0-based indices per particle, sorted)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    if not r_list > 0:
        raise ValueError(f"r_list = {r_list} m must be > 0")
    k = kernels()
    total, ierr = k.build_neighbours(x.T, float(r_list))
    if int(ierr) != 0:
        k.invalidate_neighbours()
        raise KernelError(int(ierr), "build_neighbours", f"{x.shape[0]} particles, r_list = {r_list} m")
    start, flat = k.get_neighbours(x.shape[0], total)
    k.invalidate_neighbours()
    start = start - 1
    flat = flat - 1
    return [flat[start[i]:start[i + 1]] for i in range(x.shape[0])]


def kernel_values(r, h: float, support: float = 3.0):
    """(W (1/m^3), (1/r) dW/dr (1/m^5), enclosed-mass fraction) of the truncated Gaussian."""
    k = kernels()
    k.set_kernel_support(support)
    r = np.ascontiguousarray(r, dtype=np.float64)
    return k.kernel_values(r, float(h))


def phase_seconds() -> dict:
    """Wall-clock seconds accumulated per phase of the step since the last clear (``PHASES``),
    plus the sums ``derivatives`` (neighbours excluded: SPH set-up, pairs and damage) and
    ``gravity``."""
    s = kernels().get_phase_seconds(len(PHASES))
    out = {name: float(v) for name, v in zip(PHASES, s)}
    out["derivatives"] = out["sph_setup"] + out["sph_pairs"] + out["damage"]
    out["gravity"] = out["gravity_build"] + out["gravity_walk"]
    return out


def clear_phase_seconds() -> None:
    kernels().clear_phase_seconds()
