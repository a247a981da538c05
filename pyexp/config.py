"""Run configuration: frozen dataclasses with their defaults in code, read from TOML and
overridden by command-line flags; unknown keys are an error naming the key.

A configuration has nine tables:

    [impact]      the physical set-up (pyexp.ic.impact): v_imp (m/s), theta_imp (deg), n_total,
                  seed, and radius (m), material, friction_angle (deg) of both bodies unless
                  [target] or [impactor] set their own
    [target]      body 0: radius, material, friction_angle, spin (rad/s), flaw_seed; unset
                  fields take [impact]'s values
    [impactor]    body 1: the same fields and mass_ratio (m_i / m_t, a shortcut for the radius);
                  unset fields copy the target's, so by default the two bodies are equal
    [numerics]    every numerical choice of pyexp.sph.Numerics (names and defaults there)
    [relaxation]  the initial-condition relaxation, pyexp.ic.Relaxation
    [settling]    settling of each body in its own gravity before the impact, pyexp.ic.Settling
    [output]      t_end (s) and what is written when: snapshot and outcome times, checkpoint
                  interval (wall-clock s), steps per call into Fortran
    [early_stop]  opt-in: stop once the largest remnant's mass and axes have settled
    [late_phase]  opt-in: a softer material once fragmentation has ended (longer time steps)

The run id is a hash of the resolved *physical* configuration (impact, numerics, relaxation,
settling, t_end, the two bodies when they are not two equal non-spinning ones, and early_stop
and late_phase when they are enabled): output cadence and the
thread count do not change what is computed, so they are not in it. ``resolved(config)`` is the fully resolved configuration as a plain dict, written into the
run directory and every snapshot.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path

from . import __version__
from .constants import G_NEWTON
from .energetics import impactor_radius
from .ic import Relaxation, Settling, body_particle_counts
from .materials import Material, basalt, ice
from .sph import Numerics, identity_fields

__all__ = ["MIN_PARTICLES", "MIN_BODY_PARTICLES", "ImpactConfig", "TargetConfig", "ImpactorConfig",
           "Body", "bodies", "body_material", "breakup_spin", "OutputConfig", "EarlyStopConfig", "LatePhaseConfig", "RunConfig", "ConfigError", "load", "from_dict",
           "resolved", "run_id", "apply_overrides", "material_of", "MATERIALS"]

#: materials known by name in configurations (chosen per body: [impact], [target], [impactor])
MATERIALS = {"basalt": basalt, "ice": ice}


class ConfigError(ValueError):
    """A bad configuration value, naming the field (the CLI exits with status 2)."""


def _number(section, name, value, minimum=None, strict_min=False, maximum=None, strict_max=False,
            integer=False):
    where = f"{section}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} = {value!r} must be a number")
    if integer and int(value) != value:
        raise ConfigError(f"{where} = {value!r} must be an integer")
    if not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r} must be finite")
    if minimum is not None and (value < minimum or (strict_min and value == minimum)):
        raise ConfigError(f"{where} = {value!r} must be {'>' if strict_min else '>='} {minimum}")
    if maximum is not None and (value > maximum or (strict_max and value == maximum)):
        raise ConfigError(f"{where} = {value!r} must be {'<' if strict_max else '<='} {maximum}")


#: the fewest particles a run takes, both bodies together: 50 per body is about 4.6 particles
#: across a body, where a remnant of one body's mass holds 50 particles (a shape needs ~20:
#: README, "Resolution limits" of analysis/atlas/first-atlas-2000/README.md); fewer made the relaxation fail
#: (n = 4) or reported a shape class for a handful of particles (n = 10)
MIN_PARTICLES = 100


#: the fewest particles either body may have: MIN_PARTICLES / 2, the equal bodies' minimum.
#: With one h for both bodies (the study's scheme) a small impactor has (R_i / R_t)^3 of the
#: target's particles; fewer than this is ~4.6 particles across it, too few for its shock, its
#: fragments or its remnant to mean anything, so such a run is refused (naming the smallest
#: n_total that resolves it)
MIN_BODY_PARTICLES = MIN_PARTICLES // 2

#: the friction_angle that means "not set" in [target] and [impactor]
UNSET_ANGLE = -1.0
#: the flaw_seed that means "derived from impact.seed and the body's index" (what equal-body
#: runs always did)
DERIVED_SEED = -1


def _body_fields(section, body):
    """Checks the fields [target] and [impactor] share."""
    for name in ("radius", "friction_angle"):
        if type(getattr(body, name)) is int:
            object.__setattr__(body, name, float(getattr(body, name)))
    if not (isinstance(body.radius, (int, float)) and body.radius >= 0.0):
        _number(section, "radius", body.radius)           # names a non-number first
        raise ConfigError(f"{section}.radius = {body.radius!r} must be > 0 m (or 0: not set)")
    _number(section, "radius", body.radius, 0.0)
    if body.friction_angle != UNSET_ANGLE:
        _number(section, "friction_angle", body.friction_angle, 0.0, maximum=90.0,
                strict_max=True)
    if body.material and body.material not in MATERIALS:
        raise ConfigError(f"{section}.material = {body.material!r} is not a known material "
                          f"(known: {', '.join(sorted(MATERIALS))})")
    spin = tuple(body.spin)
    if len(spin) != 3:
        raise ConfigError(f"{section}.spin = {list(spin)!r} must be an angular-velocity vector "
                          "of 3 components (rad/s, impact frame)")
    for value in spin:
        _number(section, "spin", value)
    object.__setattr__(body, "spin", tuple(float(v) for v in spin))
    if body.flaw_seed != DERIVED_SEED:
        _number(section, "flaw_seed", body.flaw_seed, 0, integer=True, maximum=2**63 - 1)


@dataclass(frozen=True)
class TargetConfig:
    """The target, body 0 (the larger one). Unset fields (radius 0, material "",
    friction_angle -1) take [impact]'s radius, material and friction_angle.

    ``spin`` is the body's angular velocity (rad/s) in the impact frame (the orbit in the x-y
    plane, the line of centres at contact along +x, the orbital angular momentum along +z),
    given after relaxation and settling; it must stay below the breakup rate
    sqrt(G M / R^3) (``breakup_spin``). ``flaw_seed`` (-1: derived from impact.seed) seeds the
    body's Weibull flaws alone, so the same body can meet other flaws."""

    radius: float = 0.0             # m; 0 = impact.radius
    material: str = ""              # "" = impact.material
    friction_angle: float = UNSET_ANGLE   # deg; -1 = impact.friction_angle
    spin: tuple = (0.0, 0.0, 0.0)   # rad/s, angular velocity vector in the impact frame
    flaw_seed: int = DERIVED_SEED   # -1 = derived from impact.seed

    def __post_init__(self):
        _body_fields("target", self)


@dataclass(frozen=True)
class ImpactorConfig:
    """The impactor, body 1 (by definition the smaller: m_i <= m_t). Unset fields copy the
    target's (so the default is two equal bodies, the study's); ``mass_ratio`` m_i / m_t in
    (0, 1] is a shortcut for the radius, R_i = R_t (q rho_t / rho_i)^(1/3) (0: not used; give
    the radius or the mass ratio, not both). Fields otherwise as ``TargetConfig``."""

    radius: float = 0.0             # m; 0 = the target's (or from mass_ratio)
    mass_ratio: float = 0.0         # m_i / m_t; 0 = from the radius
    material: str = ""              # "" = the target's
    friction_angle: float = UNSET_ANGLE   # deg; -1 = the target's
    spin: tuple = (0.0, 0.0, 0.0)   # rad/s
    flaw_seed: int = DERIVED_SEED   # -1 = derived from impact.seed

    def __post_init__(self):
        if type(self.mass_ratio) is int:
            object.__setattr__(self, "mass_ratio", float(self.mass_ratio))
        _number("impactor", "mass_ratio", self.mass_ratio, 0.0)
        if self.mass_ratio > 1.0:
            raise ConfigError(f"impactor.mass_ratio = {self.mass_ratio!r} must be <= 1: the "
                              "impactor is by definition the smaller body (swap the bodies)")
        _body_fields("impactor", self)
        if self.mass_ratio > 0.0 and self.radius > 0.0:
            raise ConfigError(f"impactor.radius = {self.radius!r} and impactor.mass_ratio = "
                              f"{self.mass_ratio!r}: give one of them, not both")


@dataclass(frozen=True)
class Body:
    """One body with every field resolved (what the set-up uses)."""

    radius: float                   # m
    material: str
    friction_angle: float           # deg
    spin: tuple                     # rad/s
    flaw_seed: int                  # -1 = derived from impact.seed and the body index

    @property
    def spinning(self) -> bool:
        return any(w != 0.0 for w in self.spin)


@dataclass(frozen=True)
class ImpactConfig:
    """The collision: two equal bodies (Sect. 3.1). The defaults are the demo's collision."""

    v_imp: float = 200.0            # m/s, relative speed at contact
    theta_imp: float = 15.0         # degrees, 0 = head-on
    n_total: int = 4000             # SPH particles in both bodies together
    radius: float = 50e3            # m, radius of each body
    material: str = "basalt"        # a name in pyexp.config.MATERIALS
    friction_angle: float = 40.0    # degrees, friction of damaged rock (Eq. 13)
    seed: int = 0                   # initial conditions and flaws

    def __post_init__(self):
        for name in ("v_imp", "theta_imp", "radius", "friction_angle"):
            value = getattr(self, name)
            if type(value) is int:
                object.__setattr__(self, name, float(value))
        _number("impact", "v_imp", self.v_imp, 0.0, strict_min=True)
        _number("impact", "theta_imp", self.theta_imp, 0.0, maximum=90.0, strict_max=True)
        _number("impact", "n_total", self.n_total, MIN_PARTICLES, integer=True)
        _number("impact", "radius", self.radius, 0.0, strict_min=True)
        _number("impact", "friction_angle", self.friction_angle, 0.0, maximum=90.0, strict_max=True)
        # the catalogue stores the seed as SQLite's 64-bit INTEGER
        _number("impact", "seed", self.seed, 0, integer=True, maximum=2**63 - 1)
        if self.material not in MATERIALS:
            raise ConfigError(f"impact.material = {self.material!r} is not a known material "
                              f"(known: {', '.join(sorted(MATERIALS))})")


@dataclass(frozen=True)
class OutputConfig:
    """When things are written. Times in s of simulated time, intervals of wall-clock in s."""

    t_end: float = 1.0e5                  # s, end of the run (Sect. 3.2: 1e5 s)
    snapshot_times: tuple = ()            # s; () = ``snapshots`` evenly spaced ones
    snapshots: int = 10                   # evenly spaced snapshots up to t_end (t = 0 included)
    outcome_times: tuple = ()             # s; the outcome is also measured at t_end
    # wall-clock s between checkpoints: what a kill -9 can lose at most. A checkpoint of 1e5
    # particles (38 MB) takes 0.06-0.08 s here, so every 120 s costs < 0.1 % of a run (was 600 s)
    checkpoint_interval: float = 120.0
    chunk_steps: int = 200                # steps per call into Fortran (progress, checks)

    def __post_init__(self):
        _number("output", "t_end", self.t_end, 0.0, strict_min=True)
        object.__setattr__(self, "snapshot_times", tuple(float(t) for t in self.snapshot_times))
        object.__setattr__(self, "outcome_times", tuple(float(t) for t in self.outcome_times))
        for name in ("snapshot_times", "outcome_times"):
            for t in getattr(self, name):
                _number("output", name, t, 0.0, maximum=self.t_end)
        _number("output", "snapshots", self.snapshots, 0, integer=True)
        _number("output", "checkpoint_interval", self.checkpoint_interval, 0.0, strict_min=True)
        _number("output", "chunk_steps", self.chunk_steps, 1, integer=True)

    def snapshot_schedule(self) -> tuple:
        if self.snapshot_times:
            return tuple(sorted(set(self.snapshot_times) | {self.t_end}))
        if self.snapshots == 0:
            return (self.t_end,)
        k = self.snapshots
        return tuple(self.t_end * i / (k - 1) for i in range(k)) if k > 1 else (self.t_end,)

    def outcome_schedule(self) -> tuple:
        return tuple(sorted(set(self.outcome_times) | {self.t_end}))


@dataclass(frozen=True)
class EarlyStopConfig:
    """Stopping a run once its outcome has settled (opt-in; DESIGN.md "Performance").

    The largest remnant is measured every ``check_every_t_acc`` t_acc (t_acc = 2 R / v_esc,
    1628 s for two 50 km basalt bodies) from contact on. The run stops, with the reason
    recorded, at the first check at least ``min_time_t_acc`` t_acc after contact at which
    every measurement of the last
    ``window_t_acc`` t_acc is within ``mass_tolerance`` (relative) of the latest M_lr / M_target
    and within ``axis_tolerance`` (absolute) of its b/a and c/a, and has the same shape class.
    These are the project's choices, not the paper's (which follows every run to 1e5 s): the
    window is long against the fall-back time of bound fragments near the remnant (~t_acc), and
    the tolerances are below the scatter between neighbouring grid points of an outcome map.
    A fragment on a long orbit can still return after the stop: ``min_time_t_acc`` bounds that.
    """

    enabled: bool = False
    check_every_t_acc: float = 1.0
    window_t_acc: float = 5.0
    min_time_t_acc: float = 10.0
    mass_tolerance: float = 0.01
    axis_tolerance: float = 0.02

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"early_stop.enabled = {self.enabled!r} must be true or false")
        for name in ("check_every_t_acc", "window_t_acc", "mass_tolerance", "axis_tolerance"):
            _number("early_stop", name, getattr(self, name), 0.0, strict_min=True)
        _number("early_stop", "min_time_t_acc", self.min_time_t_acc, 0.0)
        if self.window_t_acc < self.check_every_t_acc:
            raise ConfigError(f"early_stop.window_t_acc = {self.window_t_acc} must be at least "
                              f"early_stop.check_every_t_acc = {self.check_every_t_acc}")


@dataclass(frozen=True)
class LatePhaseConfig:
    """A softer material once fragmentation has ended (opt-in; checked by `pyexp verify --only late_phase`).

    The time step is set by the P-wave speed (4.6 km/s in basalt) while the reaccumulating
    rubble moves at ~v_esc = 61 m/s; once nothing fractures any more, the elastic stiffness
    no longer matters for the outcome, only that the rubble is nearly incompressible and
    frictional. So, as Raducan & Jutzi 2022 (PSJ 3, 128) do for the late stage of crater
    formation, the run switches to the same material with its bulk and shear stiffness
    (Tillotson A, B and the shear modulus) multiplied by ``stiffness_factor``, with fracture
    off: wave speeds drop by sqrt(factor) and the step grows by 1/sqrt(factor) (2x at the
    default 0.25). Pressure (compressed particles' densities are raised to keep it), friction,
    cohesion and the damage reached are kept. The default is the softest of 0.01, 0.1 and 0.25
    that kept the elongated merger of a 200 m/s, 15 deg collision within the tolerances of
    the opt-in schemes, 5 % in M_lr and 0.05 in b/a and c/a (at 2000 particles, to 3e4 s: b/a 0.32 and 0.26 at 0.1 against 0.24 with the full
    physics, and a split into two bodies at 0.01; docs/performance.md).

    The switch happens at the first check (every ``check_every_t_acc`` t_acc after contact,
    not before ``min_time_t_acc`` t_acc after it) at which the damaged mass (D above
    ``damaged_threshold``) has
    grown by less than ``damage_growth_tolerance`` of the total since the previous check, the
    mass-weighted rms speed in the centre-of-mass frame is below ``mach_limit`` times the
    softened material's bulk sound speed at rest, sqrt(stiffness_factor A / rho0) (the Tillotson
    c_s at rho = rho0, u = 0; 1.57 km/s for basalt at 0.25), and no second remnant heavier than
    ``second_remnant_limit`` M_target is bound to the largest (friends-of-friends groups,
    two-body energy of their centres of mass): bodies that will collide again must do so with
    the full physics. (Without that last condition a 200 m/s, 15 deg graze-and-merge, at the
    then default stiffness factor 0.01, switched between its two contacts and ended as a
    hemispherical single body of M_lr = 0.88 instead of an elongated merger of 1.91; commit
    02d721e.) The run records when it switched.
    """

    enabled: bool = False
    stiffness_factor: float = 0.25
    check_every_t_acc: float = 0.25
    min_time_t_acc: float = 1.0
    damage_growth_tolerance: float = 1e-3
    mach_limit: float = 0.3
    second_remnant_limit: float = 0.05
    damaged_threshold: float = 0.5

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"late_phase.enabled = {self.enabled!r} must be true or false")
        _number("late_phase", "stiffness_factor", self.stiffness_factor, 0.0, strict_min=True,
                maximum=1.0)
        for name in ("check_every_t_acc", "damage_growth_tolerance", "mach_limit"):
            _number("late_phase", name, getattr(self, name), 0.0, strict_min=True)
        _number("late_phase", "second_remnant_limit", self.second_remnant_limit, 0.0)
        _number("late_phase", "damaged_threshold", self.damaged_threshold, 0.0, strict_min=True,
                maximum=1.0, strict_max=True)
        _number("late_phase", "min_time_t_acc", self.min_time_t_acc, 0.0)


@dataclass(frozen=True)
class RunConfig:
    impact: ImpactConfig = field(default_factory=ImpactConfig)
    numerics: Numerics = field(default_factory=Numerics)
    relaxation: Relaxation = field(default_factory=Relaxation)
    settling: Settling = field(default_factory=Settling)
    output: OutputConfig = field(default_factory=OutputConfig)
    early_stop: EarlyStopConfig = field(default_factory=EarlyStopConfig)
    late_phase: LatePhaseConfig = field(default_factory=LatePhaseConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    impactor: ImpactorConfig = field(default_factory=ImpactorConfig)

    def __post_init__(self):
        _check_bodies(self)


def body_material(body: Body) -> Material:
    """The body's material with its friction angle."""
    return replace(MATERIALS[body.material](), friction_angle=float(body.friction_angle))


def bodies(config: RunConfig) -> tuple:
    """(target, impactor) as ``Body``, every unset field resolved (see ``TargetConfig`` and
    ``ImpactorConfig``)."""
    imp, t, i = config.impact, config.target, config.impactor
    target = Body(radius=t.radius or imp.radius, material=t.material or imp.material,
                  friction_angle=imp.friction_angle if t.friction_angle == UNSET_ANGLE
                  else t.friction_angle, spin=t.spin, flaw_seed=t.flaw_seed)
    material = i.material or target.material
    if i.mass_ratio > 0.0:
        radius = impactor_radius(target.radius, i.mass_ratio, MATERIALS[target.material]().rho0,
                                 MATERIALS[material]().rho0)
    else:
        radius = i.radius or target.radius
    impactor = Body(radius=radius, material=material,
                    friction_angle=target.friction_angle if i.friction_angle == UNSET_ANGLE
                    else i.friction_angle, spin=i.spin, flaw_seed=i.flaw_seed)
    return target, impactor


def breakup_spin(body: Body) -> float:
    """sqrt(G M / R^3) = sqrt(4/3 pi G rho0) (rad/s): the spin at which a sphere's equator
    is weightless (centrifugal = gravitational acceleration); 2.0 h period for basalt."""
    rho0 = MATERIALS[body.material]().rho0
    return math.sqrt(4.0 / 3.0 * math.pi * G_NEWTON * rho0)


def _nominal_mass(body: Body) -> float:
    return 4.0 / 3.0 * math.pi * body.radius**3 * MATERIALS[body.material]().rho0


def _check_bodies(config: RunConfig) -> None:
    """What needs both bodies: the impactor is the smaller, spins below breakup, enough
    particles in the impactor."""
    target, impactor = bodies(config)
    ratio = _nominal_mass(impactor) / _nominal_mass(target)
    if ratio > 1.0 + 1e-12:
        raise ConfigError(f"impactor.radius = {impactor.radius!r} m ({impactor.material}) makes "
                          f"the impactor heavier than the target (m_i / m_t = {ratio:.4g}): the "
                          "impactor is by definition the smaller body (swap the bodies)")
    for name, body in (("target", target), ("impactor", impactor)):
        rate, limit = math.sqrt(sum(w * w for w in body.spin)), breakup_spin(body)
        if rate >= limit:
            raise ConfigError(
                f"{name}.spin = {list(body.spin)!r} rad/s (|omega| = {rate:.4g} rad/s, period "
                f"{2 * math.pi / rate / 3600:.3g} h) is at or above the breakup rate "
                f"sqrt(G M / R^3) = {limit:.4g} rad/s (period {2 * math.pi / limit / 3600:.3g} h) "
                f"of a {body.material} sphere: it would shed mass from its equator")
    n_total = config.impact.n_total
    n_t, n_i = body_particle_counts(n_total, target.radius, impactor.radius)
    if n_i < MIN_BODY_PARTICLES:
        need = _smallest_n_total(target.radius, impactor.radius)
        advice = (f"use n_total >= {need}" if need <= MAX_SENSIBLE_PARTICLES else
                  f"that takes n_total >= {need:.3g}, beyond any run")
        raise ConfigError(f"impact.n_total = {n_total} gives the impactor (R_i = "
                          f"{impactor.radius:.4g} m) only {n_i} particles at the target's "
                          f"resolution; it needs at least {MIN_BODY_PARTICLES} "
                          f"(MIN_BODY_PARTICLES): {advice}")


#: the largest n_total a refusal suggests as such (a larger one is said to be beyond any run)
MAX_SENSIBLE_PARTICLES = 10**10


def _smallest_n_total(radius_target: float, radius_impactor: float) -> int:
    """The smallest n_total whose impactor gets MIN_BODY_PARTICLES (body_particle_counts):
    about (MIN_BODY_PARTICLES - 1/2) (1 + v) / v for the volume ratio v, adjusted to the
    rounding of the counts."""
    volume = (radius_impactor / radius_target) ** 3
    guess = (MIN_BODY_PARTICLES - 0.5) * (1.0 + volume) / volume
    if not guess < 10 * MAX_SENSIBLE_PARTICLES:
        return int(min(guess, 1e300)) if math.isfinite(guess) else 10**300
    need = max(int(guess) - 3, 4)
    while body_particle_counts(need, radius_target, radius_impactor)[1] < MIN_BODY_PARTICLES:
        need += 1
    return need


_SECTIONS = {"impact": ImpactConfig, "numerics": Numerics, "relaxation": Relaxation,
             "settling": Settling, "output": OutputConfig, "early_stop": EarlyStopConfig,
             "late_phase": LatePhaseConfig, "target": TargetConfig, "impactor": ImpactorConfig}


def _typed(section, f, value):
    """``value`` for the field ``f`` of ``[section]``, of the field's type, or ConfigError naming
    it: booleans are booleans (``"no"`` and ``0`` are not false), integers are integers
    (``400.0`` is refused: one spelling, one run id), a float may be written as an integer (50
    and 50.0 are the same physical value: one run id for both), lists become tuples."""
    default = f.default if f.default is not MISSING else f.default_factory()
    where = f"{section}.{f.name} = {value!r}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string")
        return value
    if isinstance(default, tuple):       # every list of the configuration is of numbers
        if not isinstance(value, (list, tuple)) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise ConfigError(f"{where} must be a list of numbers")
        return tuple(value)
    return tuple(value) if isinstance(value, list) else value


def _build(section, cls, values):
    if not isinstance(values, dict):
        raise ConfigError(f"[{section}] must be a table, got {values!r}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown key{'s' if len(unknown) > 1 else ''} in [{section}]: "
                          f"{', '.join(unknown)} (known: {', '.join(sorted(known))})")
    kwargs = dict(values)
    for f in fields(cls):
        if f.name in kwargs:
            kwargs[f.name] = _typed(section, f, kwargs[f.name])
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"[{section}]: {exc}") from exc


def from_dict(data: dict) -> RunConfig:
    """A RunConfig from a dict of tables (as TOML gives); missing keys take their defaults."""
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"unknown table{'s' if len(unknown) > 1 else ''}: {', '.join(unknown)} "
                          f"(known: {', '.join(_SECTIONS)})")
    tables = {name: _build(name, cls, data.get(name, {})) for name, cls in _SECTIONS.items()}
    try:
        return RunConfig(**tables)
    except ConfigError:
        raise
    except (ValueError, ArithmeticError) as exc:     # e.g. a radius of 1e-300 or 1e300 m
        target, impactor = tables["target"], tables["impactor"]
        radii = (f"impact.radius = {tables['impact'].radius!r}, target.radius = "
                 f"{target.radius!r}, impactor.radius = {impactor.radius!r}, "
                 f"impactor.mass_ratio = {impactor.mass_ratio!r}")
        raise ConfigError(f"the bodies cannot be set up ({radii}): {exc}") from exc


def load(path) -> RunConfig:
    """Reads a TOML configuration file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")       # TOML is UTF-8 by its specification
    except OSError as exc:
        raise ConfigError(f"cannot read configuration {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"configuration {path} is not UTF-8 text, as TOML must be (byte "
                          f"{exc.start}: {exc.reason})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed TOML in {path}: {exc}") from exc
    return from_dict(data)


def _parse_value(text):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text                        # a bare string (e.g. a material name)


def apply_overrides(config: RunConfig, overrides: dict) -> RunConfig:
    """Overrides ``{"section.key": value}`` (values may be TOML literals as strings)."""
    data = resolved_tables(config)
    for dotted, value in overrides.items():
        section, _, key = dotted.partition(".")
        if section not in _SECTIONS or not key:
            raise ConfigError(f"override {dotted!r} must be section.key with section one of "
                              f"{', '.join(_SECTIONS)}")
        data[section][key] = _parse_value(value) if isinstance(value, str) else value
    return from_dict(data)


def resolved_tables(config: RunConfig) -> dict:
    return {name: asdict(getattr(config, name)) for name in _SECTIONS}


def resolved(config: RunConfig) -> dict:
    """The fully resolved configuration, with the code version, the setup revision and the run
    id (JSON-able)."""
    tables = resolved_tables(config)
    return {**tables, "run_id": run_id(config), "code_version": __version__,
            "setup_revision": SETUP_REVISION}


#: Revision of what a configuration's set-up means, part of every run id: bump it when the same
#: configuration starts from other initial conditions, so that results made before are never
#: taken for the new ones (their run directories stay, under their old ids).
#: 2 (pyexp 0.2.0): both bodies of exactly n_total // 2 particles and exactly the nominal mass
#: 4/3 pi R^3 rho0; before, the number of particles kept varied with the seed (1014 and 996).
SETUP_REVISION = 2


def run_id(config: RunConfig) -> str:
    """Hash of the resolved physical configuration and ``SETUP_REVISION`` (16 hex digits)."""
    tables = resolved_tables(config)
    target, impactor = bodies(config)
    # two equal non-spinning bodies with derived flaw seeds (all runs before [target] and
    # [impactor] existed) are identified by [impact] alone, with the target's resolved values
    impact = dict(tables["impact"], radius=target.radius, material=target.material,
                  friction_angle=target.friction_angle)
    physical = {"impact": impact, "numerics": identity_fields(config.numerics),
                "relaxation": tables["relaxation"], "settling": tables["settling"],
                "t_end": config.output.t_end, "setup_revision": SETUP_REVISION}
    equal = asdict(impactor) == asdict(target) and not target.spinning \
        and target.flaw_seed == DERIVED_SEED
    if not equal:
        physical["bodies"] = {"target": asdict(target), "impactor": asdict(impactor)}
    # opt-in schemes change what is computed; disabled, they leave the ids of earlier runs alone
    for name in ("early_stop", "late_phase"):
        if tables[name]["enabled"]:
            physical[name] = tables[name]
    text = json.dumps(physical, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def material_of(impact: ImpactConfig) -> Material:
    """The configured material with the configured friction angle."""
    return replace(MATERIALS[impact.material](), friction_angle=float(impact.friction_angle))


def to_toml(config: RunConfig) -> str:
    """The configuration as TOML (for the run directory)."""
    lines = []
    for name, table in resolved_tables(config).items():
        lines.append(f"[{name}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    return str(value)
