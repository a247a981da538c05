"""Material parameters (SI units), each with its reference.

Basalt is the material of Sugiura, Kobayashi & Inutsuka 2018 (Sect. 2.1-2.2), who take the
Tillotson parameters, the shear modulus and the Weibull flaw parameters of Benz & Asphaug 1999
(Icarus 142, 5, Table II). Choices the paper leaves open are documented fields of the dataclass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

__all__ = ["Material", "basalt", "softened"]


@dataclass(frozen=True)
class Material:
    """An elastic solid with a Tillotson equation of state (all values SI).

    Tillotson (1962) parameters: ``rho0`` (kg/m^3), ``tillotson_a``, ``tillotson_b``
    (dimensionless), ``bulk_a`` = A and ``bulk_b`` = B (Pa), ``e0``, ``e_iv``, ``e_cv`` (J/kg),
    ``alpha``, ``beta`` (dimensionless). ``shear_modulus`` mu (Pa) for Hooke's law (Eq. 8).

    ``rho_min_cold`` (kg/m^3): below this density the elastic part of the cold expanded
    Tillotson pressure is held constant (cut-off at the minimum of A mu + B mu^2, i.e.
    rho0 (1 - A / (2 B)) by default); see ``fortran/eos_tillotson.f90``.
    ``cs_min_fraction``: floor of the bulk sound speed in units of sqrt(A / rho0), a numerical
    floor where the cold expanded curve is flat.
    ``weibull_m`` and ``weibull_k`` (m^-3): flaw distribution of Benz & Asphaug 1995/1999, used by
    the fracture model. ``crack_speed_fraction``: crack growth speed in units of the longitudinal
    wave speed (0.4, Benz & Asphaug 1995).

    Yield (``fortran/plasticity.f90``): intact rock after Collins et al. 2004 with ``cohesion``
    Y_0 (Pa), ``intact_friction`` mu_i and ``yield_limit`` Y_M (Pa; 0 = no yield);
    ``friction_angle`` (degrees) of damaged rock, mu_d = tan(friction_angle) (Eq. 13; 40 deg in
    the paper).
    """

    name: str
    rho0: float
    tillotson_a: float
    tillotson_b: float
    bulk_a: float
    bulk_b: float
    e0: float
    e_iv: float
    e_cv: float
    alpha: float
    beta: float
    shear_modulus: float
    rho_min_cold: float
    cs_min_fraction: float = 0.01
    weibull_m: float = 9.0
    weibull_k: float = 4.0e35
    crack_speed_fraction: float = 0.4
    cohesion: float = 0.0
    intact_friction: float = 0.0
    yield_limit: float = 0.0
    friction_angle: float = 40.0
    reference: str = ""

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"material {self.name!r}: {f.name} = {value} is not finite")
        positive = ("rho0", "bulk_a", "e0", "e_iv", "e_cv", "rho_min_cold")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"material {self.name!r}: {name} = {getattr(self, name)} must be > 0")
        if self.shear_modulus < 0:
            raise ValueError(f"material {self.name!r}: shear_modulus = {self.shear_modulus} must be >= 0")
        if not self.e_iv < self.e_cv:
            raise ValueError(f"material {self.name!r}: e_iv = {self.e_iv} must be below e_cv = {self.e_cv}")
        if not 0.0 <= self.friction_angle < 90.0:
            raise ValueError(f"material {self.name!r}: friction_angle = {self.friction_angle} deg "
                             "must be in [0, 90)")
        if self.yield_limit < 0 or self.cohesion < 0 or self.intact_friction < 0:
            raise ValueError(f"material {self.name!r}: cohesion, intact_friction and yield_limit "
                             "must be >= 0")
        if self.yield_limit > 0 and not self.cohesion < self.yield_limit:
            raise ValueError(f"material {self.name!r}: cohesion = {self.cohesion} Pa must be below "
                             f"yield_limit = {self.yield_limit} Pa")
        if self.rho_min_cold > self.rho0:
            raise ValueError(f"material {self.name!r}: rho_min_cold = {self.rho_min_cold} exceeds rho0")

    def tillotson_parameters(self) -> tuple:
        """The EoS parameters in the order of the kernels' ``set_material`` and
        ``eos_parameters`` (``fortran/api.f90``): rho0, a, b, A, B, E0, E_iv, E_cv, alpha, beta,
        shear modulus, rho_min_cold, cs_min_fraction."""
        return (self.rho0, self.tillotson_a, self.tillotson_b, self.bulk_a, self.bulk_b, self.e0,
                self.e_iv, self.e_cv, self.alpha, self.beta, self.shear_modulus,
                self.rho_min_cold, self.cs_min_fraction)

    @property
    def bulk_sound_speed(self) -> float:
        """sqrt(A / rho0) (m/s): the bulk sound speed of the uncompressed cold material."""
        return math.sqrt(self.bulk_a / self.rho0)

    @property
    def damaged_friction(self) -> float:
        """mu_d = tan(friction_angle), Eq. (13)."""
        return math.tan(math.radians(self.friction_angle))

    @property
    def youngs_modulus(self) -> float:
        """E = 9 K mu / (3 K + mu) (Pa), K = A."""
        k, mu = self.bulk_a, self.shear_modulus
        return 9.0 * k * mu / (3.0 * k + mu)

    @property
    def longitudinal_wave_speed(self) -> float:
        """sqrt((K + 4/3 mu) / rho0) (m/s) with K = A, the P-wave speed of a bar in 3-D strain."""
        return math.sqrt((self.bulk_a + 4.0 / 3.0 * self.shear_modulus) / self.rho0)


def basalt() -> Material:
    """Basalt of Benz & Asphaug 1999 (Table II), as used by Sugiura et al. 2018."""
    bulk_a = 26.7e9
    bulk_b = 26.7e9
    rho0 = 2700.0
    return Material(
        name="basalt",
        rho0=rho0,
        tillotson_a=0.5,
        tillotson_b=1.5,
        bulk_a=bulk_a,
        bulk_b=bulk_b,
        e0=487.0e6,
        e_iv=4.72e6,
        e_cv=18.2e6,
        alpha=5.0,
        beta=5.0,
        shear_modulus=22.7e9,
        rho_min_cold=rho0 * (1.0 - bulk_a / (2.0 * bulk_b)),
        weibull_m=9.0,
        weibull_k=4.0e29 * 1.0e6,  # 4e29 cm^-3 = 4e35 m^-3
        # intact-rock yield, Y_i = Y_0 + mu_i p / (1 + mu_i p / (Y_M - Y_0)) (Collins et al. 2004,
        # MAPS 39, 217, as used by Jutzi 2015, PSS 107, 3). Sources of the three values:
        # - Y_M = 3.5 GPa: the von Mises yield strength of basalt in Benz & Asphaug 1999 (the
        #   same table as the Tillotson and Weibull values above), the high-pressure limit.
        # - mu_i = 2.0: the coefficient of internal friction of intact rock of Collins et al. 2004
        #   (also the default of miluphcuda's implementation of the Collins/Jutzi model).
        # - Y_0 = 10 MPa: a documented choice, not a cited basalt value (Jutzi 2015's parameter
        #   table could not be consulted here). Jutzi 2015 finds cohesion negligible for targets
        #   much larger than 1 km, the regime of the 50 km bodies of the study.
        # In tension the intact strength is held at Y_0, so tensile failure is the fracture
        # model's (module plasticity).
        cohesion=10.0e6,
        intact_friction=2.0,
        yield_limit=3.5e9,
        friction_angle=40.0,
        reference="Benz & Asphaug 1999, Icarus 142, 5, Table II (Tillotson 1962 basalt)",
    )


def softened(material: Material, stiffness_factor: float) -> Material:
    """``material`` with its Tillotson A and B and its shear modulus multiplied by
    ``stiffness_factor``: the same density, strength and friction, wave speeds lower by
    sqrt(stiffness_factor) (the late-phase scheme of pyexp.config.LatePhaseConfig and the
    orbit problems of pyexp.verification)."""
    if not 0.0 < stiffness_factor <= 1.0:
        raise ValueError(f"stiffness_factor = {stiffness_factor} must be in (0, 1]")
    return replace(material, name=f"{material.name} x{stiffness_factor:g} stiffness",
                   bulk_a=material.bulk_a * stiffness_factor,
                   bulk_b=material.bulk_b * stiffness_factor,
                   shear_modulus=material.shear_modulus * stiffness_factor)
