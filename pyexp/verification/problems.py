"""Single physics verification problems, each with its reference number.

Each problem builds its own set-up (a lattice of particles, no collision), runs the kernels and
returns a dict of measured figures beside the reference each is checked against; the tests
assert on these figures, and ``pyexp.verification.registry`` names the one figure of each that
``pyexp verify`` checks, with its bound. SI units throughout. (Multi-run studies and anything
that runs the collision set-up of ``pyexp.ic`` are in ``pyexp.verification.studies``.)

References of the problems:
- elastic_wave_speed: the P-wave speed sqrt((K + 4/3 mu) / rho0) of a uniaxial-strain pulse.
- rigid_rotation: Bonet & Lok 1999 (the corrected gradient is exact for a rigid rotation).
- energy_oscillation, momentum_budget: conservation of energy, momentum, angular momentum.
- kepler_orbit: the Kepler two-body solution (kepler_separation).
- hydrostatic_sphere: the hydrostatic profile 2/3 pi G rho^2 (R^2 - r^2) (fluid) and Love 1911
  (the self-gravitating elastic sphere).
- pulled_block: a material-point test of the fracture model (Benz & Asphaug 1995 flaws).
- block_on_slope, column_collapse: Coulomb friction of damaged rock, mu_d = tan 40 deg (Eq. 13).
- planar_shock: the Rankine-Hugoniot jump conditions with the Tillotson EoS (tillotson_hugoniot).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .. import gravity, lattice, sph
from ..constants import G_NEWTON, STANDARD_GRAVITY
from ..materials import basalt, softened
from ..sph import Numerics
from ..state import ParticleState

#: the foundation problems are posed for an elastic solid without self-gravity
NO_GRAVITY = Numerics(self_gravity=False, fracture=False, plasticity=False)

__all__ = [
    "NO_GRAVITY", "elastic_wave_speed", "rigid_rotation", "energy_oscillation", "random_cube",
    "momentum_budget", "soft_basalt", "kepler_separation", "kepler_orbit", "hydrostatic_sphere",
    "pulled_block", "block_on_slope", "column_collapse", "LATERAL_RELEASE_RATIO",
    "tillotson_hugoniot", "planar_shock_run", "planar_shock"]


def elastic_wave_speed(shape=(96, 24, 24), spacing=1000.0, amplitude=1.0, width=6.0,
                       steps=20, core=3.0, stress_force="paper") -> dict:
    """A right-going longitudinal (uniaxial-strain) pulse in a basalt bar; its speed is compared
    with sqrt((K + 4/3 mu) / rho0), K = A of Tillotson.

    The measured speed is below c_L by the kernel's dispersion, which falls as (h / width)^2:
    -4.6 %, -2.2 %, -1.2 % for width = 4, 6, 8 spacings (h = 1 spacing).

    The pulse v_x = amplitude exp(-((x - x0) / (width spacing))^2) is set up with the density and
    deviatoric stress of a pure right-going plane P wave (strain -v/c), so that it does not split.
    Its speed is the slope of the position of its peak along the bar's core (|y|, |z| < core
    spacings), which the release waves from the free sides reach only after ~ (half width - core)
    / c, beyond the measured interval. ``stress_force``: Numerics.stress_force.
    """
    material = basalt()
    state = lattice.box(shape, spacing, material,
                        numerics=replace(NO_GRAVITY, stress_force=stress_force))
    c_expected = material.longitudinal_wave_speed
    x0 = -0.25 * shape[0] * spacing
    vx = amplitude * np.exp(-(((state.x[:, 0] - x0) / (width * spacing)) ** 2))
    strain = -vx / c_expected
    state.v[:, 0] = vx
    state.rho[:] = material.rho0 * (1.0 - strain)
    mu = material.shear_modulus
    state.s[:, 0] = 4.0 / 3.0 * mu * strain
    state.s[:, 1] = -2.0 / 3.0 * mu * strain
    state.s[:, 2] = -2.0 / 3.0 * mu * strain
    in_core = (np.abs(state.x[:, 1]) < core * spacing) & (np.abs(state.x[:, 2]) < core * spacing)

    plane = np.rint(state.x[in_core, 0] / spacing + 0.5 * (shape[0] - 1)).astype(int)
    count = np.bincount(plane, minlength=shape[0])

    def centroid():
        # mean v_x of each lattice plane of the core; the centroid of the part of that profile
        # above half its maximum tracks the pulse's peak, not its tails
        profile = np.bincount(plane, weights=state.v[in_core, 0], minlength=shape[0]) / count
        w = np.maximum(profile - 0.5 * profile.max(), 0.0)
        x_plane = (np.arange(shape[0]) - 0.5 * (shape[0] - 1)) * spacing
        return float(np.sum(x_plane * w) / np.sum(w))

    times, positions = [state.t], [centroid()]
    t0 = time.perf_counter()
    for _ in range(steps):
        sph.advance(state, 1)
        times.append(state.t)
        positions.append(centroid())
    slope = np.polyfit(times, positions, 1)[0]
    return {"measured_m_per_s": float(slope), "expected_m_per_s": c_expected,
            "relative_error": float(slope / c_expected - 1.0), "n": state.n, "steps": steps,
            "distance_spacings": (positions[-1] - positions[0]) / spacing,
            "wall_seconds": time.perf_counter() - t0}


def rigid_rotation(n=4000, radius=10e3, omega=1e-4, steps=10, jitter=0.3, corrected=True,
                   stress_force="paper") -> dict:
    """A jittered-lattice sphere spinning rigidly (v = omega x r): with the Bonet-Lok correction
    the velocity gradient is exactly antisymmetric (no strain rate) and no deviatoric stress grows.

    ``corrected=False`` switches the correction off, so every particle uses the uncorrected SPH
    gradient: the comparison the correction is judged by. ``stress_force``: Numerics.stress_force.
    Returns the largest strain-rate component over omega at t = 0 and the largest |S| after
    ``steps`` steps, with 2 mu omega (omega t) t as the scale of stress a second-order error
    (particles flying on straight lines) would cause.
    """
    numerics = replace(NO_GRAVITY, bonet_lok=corrected, stress_force=stress_force)
    state = lattice.sphere(n, radius, numerics=numerics, jitter=jitter, seed=1)
    w = np.array([0.0, 0.0, omega])
    state.v[:] = np.cross(w, state.x)
    grad, n_fallback = sph.velocity_gradient(state)
    strain = 0.5 * (grad + np.transpose(grad, (0, 2, 1)))
    rot = 0.5 * (grad - np.transpose(grad, (0, 2, 1)))
    exact_rot = np.array([[0.0, -omega, 0.0], [omega, 0.0, 0.0], [0.0, 0.0, 0.0]])
    sph.advance(state, steps)
    mu = state.materials[0].shear_modulus
    return {"max_strain_rate_over_omega": float(np.abs(strain).max() / omega),
            "max_rotation_error_over_omega": float(np.abs(rot - exact_rot).max() / omega),
            "bonet_lok_fallbacks": n_fallback, "max_deviatoric_stress_pa": float(np.abs(state.s).max()),
            "second_order_stress_scale_pa": 2.0 * mu * omega**2 * state.t**2,
            "t": state.t, "n": state.n}


def energy_oscillation(n=2000, radius=10e3, strain_rate=1e-3, periods=2.0, numerics=None) -> dict:
    """A basalt sphere set breathing (v = strain_rate r, radial) oscillates elastically; the total
    energy (kinetic + internal; the elastic energy is part of u) is compared with its initial
    value over ``periods`` estimated periods 4 R / c_L. Returns the largest |E(t) - E(0)| over the
    largest kinetic energy."""
    material = basalt()
    state = lattice.sphere(n, radius, material, numerics=numerics or NO_GRAVITY)
    state.v[:] = strain_rate * state.x
    e0 = state.kinetic_energy() + state.internal_energy()
    ke_max = state.kinetic_energy()
    t_end = periods * 4.0 * radius / material.longitudinal_wave_speed
    errors, ke = [], []
    steps = 0
    while state.t < t_end:
        steps += sph.advance(state, 1, t_stop=t_end)["steps"]
        e = state.kinetic_energy() + state.internal_energy()
        errors.append(abs(e - e0))
        ke.append(state.kinetic_energy())
    ke_max = max(ke_max, max(ke))
    return {"max_energy_error_over_max_kinetic": float(max(errors) / ke_max),
            "final_energy_error_over_max_kinetic": float(errors[-1] / ke_max),
            "min_over_max_kinetic": float(min(ke) / ke_max), "steps": steps, "t": state.t,
            "n": state.n}


def random_cube(n_side=8, spacing=100.0, seed=3, deviatoric=True, uniform_density=False) -> ParticleState:
    """A jittered cube with random velocities (~10 m/s), densities, internal energies and
    (optionally) random symmetric traceless deviatoric stresses (~10 MPa)."""
    rng = np.random.default_rng(seed)
    state = lattice.box((n_side,) * 3, spacing, numerics=NO_GRAVITY, jitter=0.4, seed=seed)
    n = state.n
    state.v[:] = rng.normal(0.0, 10.0, (n, 3))
    if not uniform_density:
        state.rho[:] *= 1.0 + rng.uniform(-0.01, 0.01, n)
    state.u[:] = rng.uniform(0.0, 1e5, n)
    if deviatoric:
        s = rng.normal(0.0, 1e7, (n, 6))
        s[:, :3] -= s[:, :3].mean(axis=1, keepdims=True)
        state.s[:] = s
    return state


def momentum_budget(state: ParticleState) -> dict:
    """Sums of the pair forces of one derivative evaluation: total force, torque and rate of
    change of kinetic + internal energy, each relative to the sum of the magnitudes of its terms."""
    sph.derivatives(state)
    f = state.m[:, None] * state.acc
    torque = np.cross(state.x, f)
    power = state.m * np.einsum("ij,ij->i", state.v, state.acc)
    heating = state.m * state.du
    return {"force_rel": float(np.linalg.norm(f.sum(axis=0)) / np.abs(f).sum()),
            "torque_rel": float(np.linalg.norm(torque.sum(axis=0)) / np.abs(torque).sum()),
            "energy_rate_rel": float(abs(power.sum() + heating.sum())
                                     / (np.abs(power).sum() + np.abs(heating).sum()))}


def _momentum_problem():
    full = momentum_budget(random_cube())
    corrected = random_cube()
    corrected.numerics = replace(corrected.numerics, stress_force="corrected")
    corrected = momentum_budget(corrected)
    isotropic = momentum_budget(random_cube(deviatoric=False))
    uniform = momentum_budget(random_cube(uniform_density=True))
    return {"force_rel": full["force_rel"], "torque_rel_pressure_only": isotropic["torque_rel"],
            "torque_rel_with_deviatoric": full["torque_rel"],
            "energy_rate_rel_uniform_density": uniform["energy_rate_rel"],
            "energy_rate_rel": full["energy_rate_rel"],
            "torque_rel_stress_force_corrected": corrected["torque_rel"],
            "energy_rate_rel_stress_force_corrected": corrected["energy_rate_rel"]}


def soft_basalt(stiffness_factor: float = 0.01):
    """Basalt with A, B and mu scaled by ``stiffness_factor``: the same density and gravity but a
    10x lower sound speed at the default factor, so orbit problems need 10x fewer steps. At 0.01
    A (267 MPa) is still 100 times the central pressure of a 50 km body (2.55 MPa)."""
    return softened(basalt(), stiffness_factor)


def kepler_separation(t, a, e, total_mass):
    """Separation (m) at time t (s) of a two-body orbit that starts at apocentre."""
    from scipy.optimize import brentq

    n_mean = np.sqrt(G_NEWTON * total_mass / a**3)
    out = []
    for ti in np.atleast_1d(t):
        mean_anomaly = np.pi + n_mean * ti
        ecc = brentq(lambda ea: ea - e * np.sin(ea) - mean_anomaly, mean_anomaly - 1.0, mean_anomaly + 1.0)
        out.append(a * (1.0 - e * np.cos(ecc)))
    return np.array(out)


def kepler_orbit(n_per_body=400, radius=50e3, r_apo=240e3, r_peri=160e3, fraction=0.5,
                 gravity_every=0, stiffness_factor=0.01, samples=40) -> dict:
    """Two elastic 50 km spheres released at apocentre of a bound orbit (not touching at
    pericentre) against the Kepler two-body solution over ``fraction`` of a period.

    Returns the largest separation error over the semi-major axis, the time of closest approach
    against T / 2, the drift of total energy (kinetic + internal + potential) over the orbital
    kinetic energy, and the largest |total momentum| over (M_total * relative speed).
    """
    material = soft_basalt(stiffness_factor)
    numerics = Numerics(gravity_every=gravity_every)
    a_body = lattice.sphere(n_per_body, radius, material, numerics, jitter=0.2, seed=5)
    b_body = lattice.sphere(n_per_body, radius, material, numerics, jitter=0.2, seed=6)
    m_body = a_body.m.sum()
    total_mass = 2.0 * m_body
    a = 0.5 * (r_apo + r_peri)
    e = (r_apo - r_peri) / (r_apo + r_peri)
    v_apo = np.sqrt(G_NEWTON * total_mass * (2.0 / r_apo - 1.0 / a))
    period = 2.0 * np.pi * np.sqrt(a**3 / (G_NEWTON * total_mass))
    x = np.vstack([a_body.x - [0.5 * r_apo, 0, 0], b_body.x + [0.5 * r_apo, 0, 0]])
    v = np.vstack([np.tile([0.0, -0.5 * v_apo, 0.0], (a_body.n, 1)),
                   np.tile([0.0, 0.5 * v_apo, 0.0], (b_body.n, 1))])
    n = x.shape[0]
    body = np.repeat([0, 1], [a_body.n, b_body.n])
    state = ParticleState(x=x, v=v, m=np.concatenate([a_body.m, b_body.m]),
                          rho=np.full(n, material.rho0), u=np.zeros(n), h=a_body.h,
                          materials=(material,), body=body, numerics=numerics)

    def separation():
        c0 = np.average(state.x[body == 0], axis=0, weights=state.m[body == 0])
        c1 = np.average(state.x[body == 1], axis=0, weights=state.m[body == 1])
        return float(np.linalg.norm(c1 - c0))

    t0 = time.perf_counter()
    times, seps, energies, momenta = [], [], [], []
    evaluations = steps = 0
    for t_target in np.linspace(0.0, fraction * period, samples + 1)[1:]:
        info = sph.advance(state, 10**9, t_stop=t_target)
        evaluations += info["gravity_evaluations"]
        steps += info["steps"]
        times.append(state.t)
        seps.append(separation())
        w = gravity.potential_energy(state.x, state.m, state.h, numerics.gravity_theta)
        energies.append(state.kinetic_energy() + state.internal_energy() + w)
        binding = abs(w)
        momenta.append(np.linalg.norm(state.momentum()))
    times, seps = np.array(times), np.array(seps)
    expected = kepler_separation(times, a, e, total_mass)
    kinetic_orbit = 0.5 * (0.5 * m_body) * v_apo**2
    # closest approach: parabola through the three samples around the minimum
    i = int(np.argmin(seps))
    i = min(max(i, 1), len(seps) - 2)
    c2, c1, _ = np.polyfit(times[i - 1:i + 2], seps[i - 1:i + 2], 2)
    t_min = -c1 / (2 * c2)
    return {"max_separation_error_over_a": float(np.max(np.abs(seps - expected)) / a),
            "pericentre_time_error_over_period": float((t_min - 0.5 * period) / period)
            if fraction > 0.5 else float("nan"),
            "energy_drift_over_orbital_kinetic": float((energies[-1] - energies[0]) / kinetic_orbit),
            "energy_drift_over_binding": float((energies[-1] - energies[0]) / binding),
            "max_energy_error_over_binding": float(np.max(np.abs(np.array(energies) - energies[0])) / binding),
            "max_momentum_over_m_v": float(max(momenta) / (total_mass * v_apo)),
            "period_s": period, "t": state.t, "steps": steps, "gravity_evaluations": evaluations,
            "n": n, "wall_seconds": time.perf_counter() - t0}


def hydrostatic_sphere(n=8000, radius=50e3, t_end=600.0, strength=False) -> dict:
    """A uniform basalt sphere with self-gravity settles; its pressure profile is compared with
    the analytic equilibrium.

    strength=False: basalt without shear strength (a fluid): the hydrostatic profile
        p(r) = 2/3 pi G rho^2 (R^2 - r^2), p_c = 2.55 MPa for R = 50 km.
    strength=True: elastic basalt: the mean stress -K div(u) of the self-gravitating elastic
        sphere (Love 1911, small strain), with g0 = 4/3 pi G rho R,
            p(r) = rho g0 R [(K/2 + 4 mu/15) - (K/2) r^2 / R^2] / (K + 4 mu/3),
        so p_c = 0.68 of the fluid value for basalt: an elastic body carries part of its
        weight by shear stress, and a hydrostatic p_c is not the right reference.
    The state starts stress-free at rho0 and oscillates about equilibrium; artificial viscosity
    damps it. The figures are the time average over the last third of the run, in the interior
    (r < 0.7 R, clear of the free-surface layer where SPH densities are deficient).
    """
    material = basalt()
    if not strength:
        material = replace(material, name="basalt without strength", shear_modulus=0.0)
    state = lattice.sphere(n, radius, material, Numerics(plasticity=False), jitter=0.2, seed=8)
    radius_eff = (3.0 * state.m.sum() / (4.0 * np.pi * material.rho0)) ** (1.0 / 3.0)
    rho, k_bulk, mu = material.rho0, material.bulk_a, material.shear_modulus
    g0 = 4.0 / 3.0 * np.pi * G_NEWTON * rho * radius_eff
    if strength:
        def analytic(rr):
            return rho * g0 * radius_eff * ((0.5 * k_bulk + 4.0 * mu / 15.0)
                                            - 0.5 * k_bulk * (rr / radius_eff) ** 2) \
                / (k_bulk + 4.0 / 3.0 * mu)
    else:
        def analytic(rr):
            return 2.0 / 3.0 * np.pi * G_NEWTON * rho**2 * (radius_eff**2 - rr**2)
    t0 = time.perf_counter()
    samples = []
    for t_sample in np.linspace(t_end / 30.0, t_end, 30):
        sph.advance(state, 10**9, t_stop=t_sample)
        if t_sample > 2.0 * t_end / 3.0:
            mean_stress = state.p - (state.s[:, 0] + state.s[:, 1] + state.s[:, 2]) / 3.0
            samples.append(mean_stress.copy())
    p_mean = np.mean(samples, axis=0)
    r = np.linalg.norm(state.x, axis=1)
    p_c_expected = float(analytic(0.0))
    central = r < 0.25 * radius_eff
    p_c = float(np.mean(p_mean[central]) + (analytic(0.0) - np.mean(analytic(r[central]))))
    # the profile in shells of 0.1 R: single particles carry pressure noise of the order of p_c
    # (p_c is a strain of only 1e-4), shell means do not
    edges = np.linspace(0.0, 0.7, 8) * radius_eff
    shell = np.digitize(r, edges) - 1
    errors = [np.mean(p_mean[shell == k] - analytic(r[shell == k])) for k in range(7)]
    return {"central_pressure_pa": p_c, "expected_central_pressure_pa": p_c_expected,
            "central_pressure_rel_error": p_c / p_c_expected - 1.0,
            "profile_max_shell_error_over_pc": float(np.max(np.abs(errors)) / p_c_expected),
            "n": state.n, "t": state.t, "steps": state.steps, "strength": strength,
            "wall_seconds": time.perf_counter() - t0}


def pulled_block(strain_rate=10.0, shape=(12, 12, 12), spacing=0.01, max_strain=2e-3, seed=4,
                 c_cfl=0.5, stop_when_broken=False, numerics_overrides=None, flaws_per_particle=None):
    """A flawed basalt block deformed homogeneously: every particle is a fixed particle moving
    with v_x = strain_rate x, so stresses and damage respond to a prescribed uniaxial strain
    history (a material-point test of the fracture model; fracture and yield on, no gravity).
    Flaws are seeded for the block's volume. Returns the final state and the history of
    (mean sigma_xx = -p_d + S_xx in Pa, D before the step, D after the step)."""
    from ..flaws import seed_flaws

    material = basalt()
    numerics = Numerics(self_gravity=False, c_cfl=c_cfl, **(numerics_overrides or {}))
    state = lattice.box(shape, spacing, material, numerics=numerics)
    state.set_flaws(seed_flaws(state.n, state.n * spacing**3, material.weibull_k,
                               material.weibull_m, seed, flaws_per_particle))
    state.fixed[:] = 1
    state.v[:, 0] = strain_rate * state.x[:, 0]
    history = []
    while strain_rate * state.t < max_strain:
        d_before = state.damage.copy()
        sph.advance(state, 1)
        history.append((float(np.mean(-state.p + state.s[:, 0])), d_before, state.damage.copy()))
        if stop_when_broken and state.damage.mean() > 0.99:
            break
    return state, history


def block_on_slope(slope_deg=20.0, t_end=2.0, stiffness_factor=5e-3, spacing=1.0,
                   block_shape=(10, 6, 5), floor_shape=(40, 14, 3), granular_layers=2) -> dict:
    """An intact basalt block resting on a floor of fixed, fully damaged (granular) basalt, under
    a uniform standard gravity (9.81 m/s^2) tilted by ``slope_deg`` (the slope is the floor). The block's
    lowest ``granular_layers`` lattice planes are fully damaged too, so that the shear at the
    contact is carried by damaged rock only (an SPH pair force averages both particles' stresses), whose cohesionless friction (Eq. 13,
    mu_d = tan 40 deg) must hold the block below the friction angle and let it slide above, at
    the Coulomb acceleration g (sin(theta) - mu_d cos(theta)). (A block of damaged material
    would itself slump at its free vertical faces.) The stiffness is scaled down (elastic strain under its weight
    still ~1e-3) so that the problem takes ~1e3 steps.

    Returns the block's displacement down the slope over t_end, and that of a frictionless slide
    (g sin(theta) t_end^2 / 2).
    """
    g0 = STANDARD_GRAVITY
    theta = np.radians(slope_deg)
    material = soft_basalt(stiffness_factor)
    numerics = Numerics(self_gravity=False, fracture=False, plasticity=True,
                        external_acceleration=(g0 * np.sin(theta), 0.0, -g0 * np.cos(theta)))
    floor = lattice.box(floor_shape, spacing, material, numerics=numerics)
    block = lattice.box(block_shape, spacing, material, numerics=numerics)
    floor_top = floor.x[:, 2].max()
    block_x = block.x + [0.0, 0.0, floor_top - block.x[:, 2].min() + spacing]
    x = np.vstack([floor.x, block_x])
    n = x.shape[0]
    state = ParticleState(x=x, v=np.zeros((n, 3)), m=np.full(n, floor.m[0]),
                          rho=np.full(n, material.rho0), u=np.zeros(n), h=floor.h,
                          materials=(material,), body=np.repeat([0, 1], [floor.n, block.n]),
                          numerics=numerics,
                          dmg3=np.concatenate([np.ones(floor.n),
                                               (block.x[:, 2] < block.x[:, 2].min()
                                                + (granular_layers - 0.5) * spacing).astype(float)]),
                          fixed=np.repeat([1, 0], [floor.n, block.n]))
    in_block = state.body == 1
    x0 = float(np.mean(state.x[in_block, 0]))
    sph.advance(state, 10**9, t_stop=t_end)
    displacement = float(np.mean(state.x[in_block, 0])) - x0
    free = 0.5 * g0 * np.sin(theta) * t_end**2
    mu_d = material.damaged_friction
    coulomb = 0.5 * g0 * max(np.sin(theta) - mu_d * np.cos(theta), 0.0) * t_end**2
    return {"displacement_m": displacement, "frictionless_displacement_m": free,
            "coulomb_displacement_m": coulomb,
            "fraction_of_free_slide": displacement / free, "slope_deg": slope_deg,
            "friction_angle_deg": material.friction_angle, "steps": state.steps, "n": n}


def column_collapse(friction=True, t_end=8.0, stiffness_factor=5e-3, spacing=1.0,
                    column_shape=(6, 6, 18), floor_shape=(36, 36, 3)) -> dict:
    """A column of fully damaged (granular) basalt on a floor of fixed damaged particles collapses
    under a uniform vertical standard gravity (9.81 m/s^2) and comes to rest as a pile. Its flank slope
    (a straight-line fit of the surface height against distance from the axis, between 20 % and
    80 % of the pile's top height) must not be steeper than the friction angle, and must be
    clearly steeper than that of a frictionless pile (friction=False: no shear strength at all).
    Returns the slope angle (degrees), the final kinetic energy per mass and the runout (m)."""
    g0 = STANDARD_GRAVITY
    material = soft_basalt(stiffness_factor)
    if not friction:
        material = replace(material, name="frictionless", friction_angle=0.0)
    numerics = Numerics(self_gravity=False, fracture=False, plasticity=True,
                        external_acceleration=(0.0, 0.0, -g0))
    floor = lattice.box(floor_shape, spacing, material, numerics=numerics)
    column = lattice.box(column_shape, spacing, material, numerics=numerics)
    column_x = column.x + [0.0, 0.0, floor.x[:, 2].max() - column.x[:, 2].min() + spacing]
    x = np.vstack([floor.x, column_x])
    n = x.shape[0]
    state = ParticleState(x=x, v=np.zeros((n, 3)), m=np.full(n, floor.m[0]),
                          rho=np.full(n, material.rho0), u=np.zeros(n), h=floor.h,
                          materials=(material,), body=np.repeat([0, 1], [floor.n, column.n]),
                          numerics=numerics, dmg3=np.ones(n),
                          fixed=np.repeat([1, 0], [floor.n, column.n]))
    pile = state.body == 1
    sph.advance(state, 10**9, t_stop=t_end)
    base = floor.x[:, 2].max() + 0.5 * spacing
    r = np.hypot(state.x[pile, 0], state.x[pile, 1])
    z = state.x[pile, 2] - base
    edges = np.arange(0.0, r.max() + spacing, spacing)
    idx = np.digitize(r, edges) - 1
    top = np.array([z[idx == k].max() if np.any(idx == k) else np.nan for k in range(len(edges) - 1)])
    centres = 0.5 * (edges[1:] + edges[:-1])
    height = np.nanmax(top)
    flank = np.isfinite(top) & (top > 0.2 * height) & (top < 0.8 * height)
    if flank.sum() >= 2:
        slope = -np.polyfit(centres[flank], top[flank], 1)[0]
    else:
        slope = 0.0
    v2 = np.einsum("ij,ij->i", state.v[pile], state.v[pile])
    angle = float(np.degrees(np.arctan(max(slope, 0.0))))
    return {"slope_angle_deg": angle, "slope_angle_excess_deg": max(angle - material.friction_angle, 0.0),
            "friction_angle_deg": material.friction_angle, "pile_height_m": float(height),
            "runout_m": float(r.max()), "final_kinetic_per_mass": float(0.5 * v2.mean()),
            "steps": state.steps, "n": n}


#: sqrt(c^2 - (U_s - u_p)^2) / U_s, the speed at which the release from a free side reaches the
#: axis of the shocked column, per unit shock speed, bounds this (0.56-0.75 on the basalt
#: Hugoniot at u_p = 0.5-5 km/s); planar_shock stops before a release at this speed would reach
#: its central column and checks the measured ratio against it
LATERAL_RELEASE_RATIO = 0.8


def tillotson_hugoniot(u_p, material) -> dict:
    """(rho, e, p, U_s, cs) behind a steady shock of particle speed u_p (m/s) into
    ``material`` at rest, with the kernels' Tillotson EoS (``pyexp.eos.hugoniot``;
    tests/hugoniot.py computes it independently, with its own formula of the EoS)."""
    from ..eos import hugoniot

    return hugoniot(u_p, material)


def _piston_block(u_p, shape, spacing, layers, numerics):
    """A strengthless basalt block of shape[0] x shape[1] x shape[2] lattice planes behind
    ``layers`` planes of piston (fixed particles at v_x = u_p) at its -x end."""
    material = replace(basalt(), name="basalt without strength", shear_modulus=0.0)
    full = (shape[0] + layers,) + tuple(shape[1:])
    state = lattice.box(full, spacing, material, numerics=numerics)
    plane = np.rint(state.x[:, 0] / spacing + 0.5 * (full[0] - 1)).astype(int) - layers
    piston = plane < 0
    state.fixed[piston] = 1
    state.v[piston, 0] = u_p
    return state, plane, material


def _front_and_behind(state, plane, core, n_planes, u_p, behind):
    """The front (m, interpolated position where the mean v_x of the core's lattice planes
    crosses u_p / 2, scanning from the undisturbed end) and the mean v_x, rho and c_s of the
    core's planes ``behind`` = (far, near) planes behind it; None before a front exists."""
    idx = plane[core]
    count = np.bincount(idx, minlength=n_planes)
    mean = lambda q: np.bincount(idx, weights=q[core], minlength=n_planes) / count  # noqa: E731
    vx, xp = mean(state.v[:, 0]), mean(state.x[:, 0])
    shocked = np.nonzero(vx >= 0.5 * u_p)[0]
    if shocked.size == 0 or shocked.max() + 1 >= n_planes:
        return None
    k = int(shocked.max())
    front = xp[k] + (xp[k + 1] - xp[k]) * (vx[k] - 0.5 * u_p) / (vx[k] - vx[k + 1])
    if k - behind[0] < 0:
        return float(front), k, np.nan, np.nan, np.nan
    window = slice(k - behind[0], k - behind[1])
    return (float(front), k, float(np.mean(vx[window])), float(np.mean(mean(state.rho)[window])),
            float(np.mean(mean(state.cs)[window])))


def planar_shock_run(u_p, shape=(34, 44, 44), spacing=1.0, layers=3, core=1.0, sample_every=2,
                     skip=5.0, behind=(9, 3), numerics=None) -> dict:
    """One planar shock: a piston at u_p (m/s) into strengthless basalt at rest (see
    ``planar_shock``). Returns the fitted shock speed, the mean particle speed and density
    behind the front, and their references on the Hugoniot of the piston speed and of the
    measured particle speed."""
    numerics = numerics or replace(NO_GRAVITY, plasticity=False)
    state, plane, material = _piston_block(u_p, shape, spacing, layers, numerics)
    core_mask = ((plane >= 0) & (np.abs(state.x[:, 1]) < core * spacing)
                 & (np.abs(state.x[:, 2]) < core * spacing))
    face = float(state.x[plane == 0, 0].min()) - 0.5 * spacing
    # the release from the free sides reaches the core at the front once it has travelled
    # (half width - core - one spacing of surface) / LATERAL_RELEASE_RATIO
    travel_max = (0.5 * shape[1] * spacing - (core + 1.0) * spacing) / LATERAL_RELEASE_RATIO
    t0 = time.perf_counter()
    times, fronts, states = [], [], []
    while True:
        sph.advance(state, sample_every)
        got = _front_and_behind(state, plane, core_mask, shape[0], u_p, behind)
        if got is None:
            if state.steps > 50 * sample_every:
                break
            continue
        front, k, u_b, rho_b, c_b = got
        if front - face > travel_max or k + 6 >= shape[0]:
            break
        times.append(state.t)
        fronts.append(front)
        if k - behind[0] >= 3:               # the window clear of the piston's first planes
            states.append((front - face, u_b, rho_b, c_b))
    times, fronts = np.array(times), np.array(fronts)
    steady = fronts - face > skip * spacing
    if steady.sum() < 4 or not states:
        raise RuntimeError(f"planar shock at {u_p} m/s: too few samples ({steady.sum()}) of a "
                           f"steady front; widen or lengthen the block")
    u_s = float(np.polyfit(times[steady], fronts[steady], 1)[0])
    u_b, rho_b, c_b = (float(np.mean([s[i] for s in states])) for i in (1, 2, 3))
    at_piston = tillotson_hugoniot(u_p, material)
    at_measured = tillotson_hugoniot(u_b, material)
    rho0 = material.rho0
    return {"u_p": u_p, "u_s": u_s, "u_s_expected": at_piston["u_s"],
            "u_s_rel_error": u_s / at_piston["u_s"] - 1.0,
            "u_behind_over_u_p": u_b / u_p, "rho_over_rho0": rho_b / rho0,
            "rho_over_rho0_expected": at_piston["rho"] / rho0,
            "rho_rel_error": rho_b / at_piston["rho"] - 1.0,
            "u_s_rel_error_at_measured_u": u_s / at_measured["u_s"] - 1.0,
            "rho_rel_error_at_measured_u": rho_b / at_measured["rho"] - 1.0,
            "lateral_ratio": float(np.sqrt(max(c_b**2 - (u_s - u_b) ** 2, 0.0)) / u_s),
            "travel_spacings": float((fronts[-1] - face) / spacing),
            "samples": int(steady.sum()), "steps": state.steps, "n": state.n, "t": state.t,
            "wall_seconds": time.perf_counter() - t0}


def planar_shock(piston_speeds=(500.0, 1000.0, 2000.0, 3000.0, 5000.0), **run_options) -> dict:
    """Planar shocks in strengthless basalt (no gravity, no fracture) driven by a piston, against
    the Tillotson Hugoniot (``tillotson_hugoniot``; tests/test_shock.py also uses the
    independent one of tests/hugoniot.py): what the artificial viscosity and the time step must
    get right for the impact shocks.

    Set-up (``planar_shock_run``): a lattice block, h = 1 spacing, whose first 3 planes at -x are
    a piston (``ParticleState.fixed``, v_x = u_p, the rest at rest). The front is sampled every
    2 steps as the interpolated position where the mean v_x of the lattice planes of the central
    column (|y|, |z| < 1 spacing) crosses u_p / 2; U_s is the least-squares slope of its position
    once it is 5 spacings from the piston. The particle speed u and density rho behind the front
    are the means over the column's planes 3-9 behind it (clear of the piston's first planes),
    averaged over the samples. The sides are free surfaces (the kernels have no periodic or
    sliding walls): their release reaches the column's axis at the front after the front has
    travelled (half width - 2 spacings) / ratio, with ratio = sqrt(c^2 - (U_s - u)^2) / U_s
    from the post-shock sound speed c; the run stops there for ratio = LATERAL_RELEASE_RATIO
    (0.8; 0.56-0.75 on the Hugoniot), and the ratio measured behind the front is returned.

    Figures, per piston speed (``rows``) and worst over them:
    - ``u_s_rel_error``, ``rho_rel_error``: against the Hugoniot state of the piston speed;
    - ``u_s_rel_error_at_measured_u``, ``rho_rel_error_at_measured_u``: against the Hugoniot
      state of the particle speed measured behind the front; whether the shock itself (the
      viscosity's jump) is right, whatever the piston delivers;
    - ``u_behind_over_u_p``: what the piston delivers.
    Measured (34 x 44 x 44 planes, README): the shock lies on the Hugoniot of its measured
    particle speed within ~3 % up to 5 km/s, but from 2 km/s the piston delivers only ~0.9 u_p:
    the first material planes pass through the velocity-held piston (a staggered or twice as
    dense piston, a 2.75 times smaller time step and a 5 times smaller dt_max did not stop
    it), so U_s against the piston speed is 5-11 % low there.
    """
    rows = [planar_shock_run(float(u), **run_options) for u in piston_speeds]
    worst = lambda key: max((r[key] for r in rows), key=abs)  # noqa: E731
    jump = max(max(abs(r["u_s_rel_error_at_measured_u"]), abs(r["rho_rel_error_at_measured_u"]))
               for r in rows)
    return {"rows": rows, "piston_speeds": [r["u_p"] for r in rows],
            "u_s": [r["u_s"] for r in rows], "u_s_expected": [r["u_s_expected"] for r in rows],
            "worst_u_s_rel_error": worst("u_s_rel_error"),
            "worst_rho_rel_error": worst("rho_rel_error"),
            "worst_u_s_rel_error_at_measured_u": worst("u_s_rel_error_at_measured_u"),
            "worst_rho_rel_error_at_measured_u": worst("rho_rel_error_at_measured_u"),
            "worst_jump_error": jump,
            "min_u_behind_over_u_p": min(r["u_behind_over_u_p"] for r in rows),
            "max_lateral_ratio": max(r["lateral_ratio"] for r in rows),
            "wall_seconds": sum(r["wall_seconds"] for r in rows)}
