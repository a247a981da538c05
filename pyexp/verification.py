"""Physics verification problems with reference numbers (DESIGN.md, "Verification").

Each problem builds its own set-up, runs the kernels and returns a dict of measured figures with
the reference value it is checked against. The tests assert on these figures; `pyexp demo` and
`pyexp verify` print them. SI units throughout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from dataclasses import replace

import numpy as np

from . import gravity, lattice, sph
from .constants import G_NEWTON, STANDARD_GRAVITY
from .materials import basalt, softened
from .sph import Numerics
from .state import ParticleState

#: the foundation problems are posed for an elastic solid without self-gravity
NO_GRAVITY = Numerics(self_gravity=False, fracture=False, plasticity=False)

__all__ = ["NO_GRAVITY", "elastic_wave_speed", "rigid_rotation", "energy_oscillation", "momentum_budget",
           "random_cube", "PROBLEMS", "run_all"]


def elastic_wave_speed(shape=(96, 24, 24), spacing=1000.0, amplitude=1.0, width=6.0,
                       steps=20, core=3.0) -> dict:
    """A right-going longitudinal (uniaxial-strain) pulse in a basalt bar; its speed is compared
    with sqrt((K + 4/3 mu) / rho0), K = A of Tillotson.

    The measured speed is below c_L by the kernel's dispersion, which falls as (h / width)^2:
    -4.6 %, -2.2 %, -1.2 % for width = 4, 6, 8 spacings (h = 1 spacing).

    The pulse v_x = amplitude exp(-((x - x0) / (width spacing))^2) is set up with the density and
    deviatoric stress of a pure right-going plane P wave (strain -v/c), so that it does not split.
    Its speed is the slope of the position of its peak along the bar's core (|y|, |z| < core
    spacings), which the release waves from the free sides reach only after ~ (half width - core)
    / c, beyond the measured interval.
    """
    material = basalt()
    state = lattice.box(shape, spacing, material, numerics=NO_GRAVITY)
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


def rigid_rotation(n=4000, radius=10e3, omega=1e-4, steps=10, jitter=0.3, corrected=True) -> dict:
    """A jittered-lattice sphere spinning rigidly (v = omega x r): with the Bonet-Lok correction
    the velocity gradient is exactly antisymmetric (no strain rate) and no deviatoric stress grows.

    ``corrected=False`` switches the correction off, so every particle uses the uncorrected SPH
    gradient: the comparison the correction is judged by.
    Returns the largest strain-rate component over omega at t = 0 and the largest |S| after
    ``steps`` steps, with 2 mu omega (omega t) t as the scale of stress a second-order error
    (particles flying on straight lines) would cause.
    """
    numerics = replace(NO_GRAVITY, bonet_lok=corrected)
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
    isotropic = momentum_budget(random_cube(deviatoric=False))
    uniform = momentum_budget(random_cube(uniform_density=True))
    return {"force_rel": full["force_rel"], "torque_rel_pressure_only": isotropic["torque_rel"],
            "torque_rel_with_deviatoric": full["torque_rel"],
            "energy_rate_rel_uniform_density": uniform["energy_rate_rel"],
            "energy_rate_rel": full["energy_rate_rel"]}


def run_all(names=None, slow=False, echo=print) -> dict:
    """Runs the problems (the quick ones, or all with slow=True), prints one line each, and
    returns {name: figures}."""
    results = {}
    if names is None:
        names = [k for k, p in PROBLEMS.items() if slow or not p[4]]
    for name in names:
        func, key, bound, text, _ = PROBLEMS[name]
        t0 = time.perf_counter()
        fig = func()
        value = fig[key]
        ok = abs(value) <= bound
        results[name] = dict(fig, passed=ok, checked=key, bound=bound)
        echo(f"{name:15s} {key} = {value:+.3e} (bound {bound:.0e}) {'ok' if ok else 'FAILED'}"
             f"  [{time.perf_counter() - t0:.1f} s]  {text}")
    return results


def write_report(results: dict, out_dir, title="pyexp verification") -> Path:
    """A short Markdown report of ``run_all``'s results: one row per problem (its figure of
    merit, the bound, pass or fail, what it checks) and a figure of |figure| / bound per problem
    (log scale; below 1 passes). Returns the path of ``report.md``."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(results)
    ratios = [max(abs(results[n][results[n]["checked"]]) / results[n]["bound"], 1e-17) for n in names]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(names) + 1.2), constrained_layout=True)
    colours = ["tab:green" if results[n]["passed"] else "tab:red" for n in names]
    ax.barh(names, ratios, color=colours)
    ax.axvline(1.0, color="k", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("|figure of merit| / bound (below 1 passes)")
    ax.invert_yaxis()
    ax.set_title(title)
    fig.savefig(out_dir / "verification.png", dpi=110)
    plt.close(fig)
    lines = [f"# {title}", "", f"{sum(r['passed'] for r in results.values())} of {len(results)} "
             "problems within their bounds.", "", "![figures of merit](verification.png)", "",
             "| problem | figure of merit | value | bound | result | what it checks |",
             "|---|---|---|---|---|---|"]
    for n in names:
        r = results[n]
        text = PROBLEMS[n][3] if n in PROBLEMS else ""
        lines.append(f"| {n} | {r['checked']} | {r[r['checked']]:.3e} | {r['bound']:.0e} | "
                     f"{'pass' if r['passed'] else '**FAIL**'} | {text} |")
    lines += ["", "All figures of every problem: `verification.json` beside this file."]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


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


def gravity_subcycling_study(intervals=(1, 4, 8, 16, 0), fraction=0.1, n_per_body=300) -> dict:
    """What sub-cycling gravity costs in accuracy: the Kepler problem of two basalt spheres over
    ``fraction`` of a period for each gravity interval k (0 = the accuracy control), against k = 1:
    separation error, energy error over the binding energy, momentum drift, tree evaluations."""
    rows = {}
    for k in intervals:
        fig = kepler_orbit(gravity_every=k, fraction=fraction, stiffness_factor=1.0,
                           n_per_body=n_per_body, samples=10)
        rows["auto" if k == 0 else str(k)] = {key: fig[key] for key in (
            "max_separation_error_over_a", "max_energy_error_over_binding", "max_momentum_over_m_v",
            "steps", "gravity_evaluations", "wall_seconds")}
    ref = rows["1"]["max_separation_error_over_a"]
    worst = max(abs(r["max_separation_error_over_a"] - ref) for r in rows.values())
    return {"rows": rows, "max_separation_error_change_vs_k1": worst}




def pulled_block(strain_rate=10.0, shape=(12, 12, 12), spacing=0.01, max_strain=2e-3, seed=4,
                 c_cfl=0.5, stop_when_broken=False, numerics_overrides=None, flaws_per_particle=None):
    """A flawed basalt block deformed homogeneously: every particle is a fixed particle moving
    with v_x = strain_rate x, so stresses and damage respond to a prescribed uniaxial strain
    history (a material-point test of the fracture model; fracture and yield on, no gravity).
    Flaws are seeded for the block's volume. Returns the final state and the history of
    (mean sigma_xx = -p_d + S_xx in Pa, D before the step, D after the step)."""
    from .flaws import seed_flaws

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


def strain_rate_dependence(rates=(100.0, 300.0, 1000.0, 3000.0), c_cfl=0.02, **kwargs) -> dict:
    """Failure stress (peak mean tensile stress) of the homogeneously pulled block against strain
    rate, and the exponent of a power-law fit, to compare with Grady & Kipp (1980):
    sigma_f ~ strain_rate^(3 / (m + 3)) = strain_rate^0.25 for m = 9.

    That law holds in the dynamic regime, where flaws activate faster than cracks grow:
    strain_rate >> (spread of a particle's flaw strains) c_g / R_s, about 100 /s for the default
    1 cm block (below it the strength tends to the rate-independent weakest-flaw limit: measured
    exponents 0.02 at 10-30 /s, 0.08 at 30-100 /s). The crack growth time R_s / c_g is only
    1 / (0.4 C_CFL) = 5 steps at C_CFL = 0.5, so the study resolves it with C_CFL = 0.02.
    Measured: failure stresses 26.1, 31.8, 51.2, 76.4 MPa at 100, 300, 1000, 3000 /s; fitted
    exponent 0.32.

    What sets the departure from 0.25 (``strain_rate_study`` below; 100-10000 /s, local slopes
    between neighbouring rates): a particle holds only ~ln N flaws and its damage is bounded by
    n_act / n_tot, so at high rates all its flaws are active and the failure time stops
    shrinking (slope -> 1), while at low rates the weakest flaw alone sets the strength (slope
    -> 0); the Grady-Kipp power law lives in between. Intact-rock yield caps the deviatoric
    stress and lowers the high-rate slopes. With the default growth law (flaw exponent 1/3) the
    exponent over 100-3000 /s is 0.32 with yield and 0.48 without; with exponent 1 (growth rates
    of the active flaws add) it is 0.16 with yield and 0.24 without, against its own prediction
    1/(m+1) = 0.10. More flaws per particle (30, 300) change the weakest flaws and the bound as
    well as the count: 0.28 and 0.14 (exponent 1/3), 0.08 and 0.01 (exponent 1), all with
    yield; no setting isolates the power law cleanly in a 1728-particle block.
    """
    peaks = []
    for rate in rates:
        _, history = pulled_block(rate, c_cfl=c_cfl, max_strain=3e-3, stop_when_broken=True, **kwargs)
        peaks.append(max(h[0] for h in history))
    slope = float(np.polyfit(np.log(rates), np.log(peaks), 1)[0])
    expected = 3.0 / (basalt().weibull_m + 3.0)
    return {"rates_per_s": list(rates), "failure_stress_pa": peaks, "exponent": slope,
            "expected_exponent": expected, "exponent_error": slope - expected}


def strain_rate_study(rates=(100.0, 300.0, 1000.0, 3000.0, 10000.0), flaw_exponents=(1.0 / 3.0, 1.0),
                      flaws_per_particle=(None, 30, 300), plasticity=(True, False)) -> list:
    """``strain_rate_dependence`` for every combination of the damage growth law's flaw-count
    exponent, the flaws per particle (None = N ln N) and intact yield on or off: one dict per
    combination with the failure stresses, the fitted exponent and the local slopes."""
    rows = []
    for a in flaw_exponents:
        for fpp in flaws_per_particle:
            for plastic in plasticity:
                r = strain_rate_dependence(rates, numerics_overrides=dict(damage_flaw_exponent=a,
                                                                          plasticity=plastic),
                                           flaws_per_particle=fpp)
                stress = np.array(r["failure_stress_pa"])
                r.update(flaw_exponent=a, flaws_per_particle=fpp, plasticity=plastic,
                         local_slopes=list(np.diff(np.log(stress)) / np.diff(np.log(rates))))
                rows.append(r)
    return rows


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


def approach_damage(v_imp=50.0, theta_deg=30.0, n_total=1000, seed=0, chunk_steps=20,
                    settling=None) -> dict:
    """The pitfall of DESIGN.md: two relaxed, uniform, stress-free bodies start 4 R apart with
    self-gravity on; each compresses under its own weight and rings, and the rebound can put its
    surface in tension and damage it before the collision. Advances the impact set-up of
    ``pyexp.ic.impact`` (full physics) until the two bodies first interact, i.e. a particle of
    one comes within the kernel support (3 h) of a particle of the other (SPH contact begins
    before the point-mass contact at 2 R), and returns the largest damage and the fraction of
    particles with D > 0.01 in each body then. ``settling``: a ``pyexp.ic.Settling`` (default:
    settle each body first, as ``ic.impact`` does). Measured at 1000 particles: unsettled, 3 %
    of each body (its surface) is damaged (max D 0.97) at 50 m/s and at 200 m/s; settled, none."""
    from scipy.spatial import cKDTree

    from . import ic

    state = ic.impact(v_imp, theta_deg, n_total, seed=seed, progress=False,
                      settling=settling or ic.Settling())
    support = state.numerics.kernel_support * state.h
    t_contact = state.info["impact"]["time_to_contact_s"]
    while True:
        a, b = state.x[state.body == 0], state.x[state.body == 1]
        gap = float(cKDTree(a).query(b, k=1)[0].min())
        if gap < support or state.t >= 2 * t_contact:
            break
        sph.advance(state, chunk_steps)
    d = state.damage
    per_body = [d[state.body == k] for k in (0, 1)]
    return {"t_first_interaction_s": state.t, "t_contact_point_masses_s": t_contact,
            "max_damage": float(d.max()),
            "max_damage_per_body": [float(x.max()) for x in per_body],
            "damaged_fraction_per_body": [float(np.mean(x > 0.01)) for x in per_body],
            "steps": state.steps, "n": state.n}


def cohesion_sensitivity(cohesions=(10e6, 1e6, 0.0), v_imp=200.0, theta_deg=15.0, n_total=1000,
                         t_end=2.0e4, seed=0, radius=50e3) -> list:
    """The outcome of one collision for several intact-rock cohesions Y_0 (Pa): a study of how
    much the one uncited strength parameter matters (Jutzi 2015 finds cohesion negligible for
    targets much larger than 1 km). Measured at the defaults: M_lr/M_target 1.910, 1.924, 1.932;
    b/a 0.24, 0.28, 0.28; c/a 0.16, 0.25, 0.22; all elongated (about 3 min per run)."""
    from . import ic, remnants

    rows = []
    for y0 in cohesions:
        material = replace(basalt(), cohesion=float(y0))
        state = ic.impact(v_imp, theta_deg, n_total, radius=radius, material=material, seed=seed,
                          progress=False)
        sph.advance(state, 10**9, t_stop=t_end)
        m_target = ic.two_body_derived(radius, material)["m_target_kg"]
        o = remnants.outcome(state.x, state.m, m_target=m_target, h=state.h)
        rows.append(dict(o.as_dict(), cohesion_pa=float(y0), steps=state.steps))
    return rows


def _kepler_default():
    return kepler_orbit(gravity_every=0, fraction=0.6, stiffness_factor=1.0, n_per_body=300)


LATE_PHASE_CONDITIONS = ((100.0, 15.0), (200.0, 15.0), (300.0, 30.0))


def _final_outcome_of_run(config, ws, label, threads, progress) -> dict:
    """Runs one collision (pyexp.simulation.run, no catalogue) and returns its final outcome,
    steps, wall time and the scheme and stop reason its run.json records."""
    from .simulation import run  # noqa: PLC0415

    r = run(config, ws, threads=threads, progress=progress, catalogue=False)
    if r.status != "done":
        raise RuntimeError(f"{label} run: {r.status} {r.error}")
    final = max(r.outcomes, key=lambda o: o["t"])
    record = json.loads((r.run_dir / "run.json").read_text())
    return {"run_id": r.run_id, "t_final_s": final["t"], "m_lr_ratio": final["m_lr_ratio"],
            "b_a": final["b_a"], "c_a": final["c_a"], "shape_class": final["shape_class"],
            "steps": r.steps, "wall_seconds": r.wall_seconds, "scheme": record.get("scheme"),
            "stop_reason": record.get("stop_reason")}


def _outcome_changes(reference: dict, other: dict) -> dict:
    """|dM/M|, |d(b/a)|, |d(c/a)| of ``other`` against ``reference`` (axis ratios that are not
    measured, None, count as unchanged only if both are None)."""
    def diff(key):
        if reference[key] is None or other[key] is None:
            return 0.0 if reference[key] == other[key] else float("inf")
        return abs(other[key] - reference[key])

    return {"m_lr_rel_change": abs(other["m_lr_ratio"] / reference["m_lr_ratio"] - 1.0),
            "b_a_change": diff("b_a"), "c_a_change": diff("c_a")}


def late_phase_comparison(conditions=LATE_PHASE_CONDITIONS, n_total=2000, t_end=3.0e4,
                          workspace=None, threads=None, progress=False) -> dict:
    """The late-phase scheme (pyexp.config.LatePhaseConfig, defaults) against the full physics:
    the same collisions run both ways to ``t_end`` (s) at low resolution, and the final
    M_lr / M_target, b/a and c/a compared (issue 9 asks for |dM/M| < 5 % and |d(b/a)|,
    |d(c/a)| < 0.05 on at least three impact conditions). Runs go into ``workspace`` (a temporary
    folder by default), so a second call with the same folder reuses them."""
    import tempfile  # noqa: PLC0415

    from . import config as cfg  # noqa: PLC0415

    ws = workspace or tempfile.mkdtemp(prefix="pyexp-late-phase-")
    rows = []
    for v_imp, theta in conditions:
        result = {}
        for scheme in ("full", "late"):
            config = cfg.from_dict({
                "impact": {"v_imp": v_imp, "theta_imp": theta, "n_total": n_total},
                "output": {"t_end": t_end, "snapshots": 2},
                "late_phase": {"enabled": scheme == "late"}})
            result[scheme] = _final_outcome_of_run(config, ws, f"{scheme} ({v_imp} m/s, {theta} deg)",
                                                   threads, progress)
        full, late = result["full"], result["late"]
        rows.append(dict({"v_imp": v_imp, "theta_imp": theta, "full": full, "late": late},
                         **_outcome_changes(full, late),
                         step_ratio=full["steps"] / max(late["steps"], 1),
                         speedup=full["wall_seconds"] / max(late["wall_seconds"], 1e-9)))
    worst = max(max(r["m_lr_rel_change"] / 0.05, r["b_a_change"] / 0.05, r["c_a_change"] / 0.05)
                for r in rows)
    return {"rows": rows, "n_total": n_total, "t_end": t_end, "workspace": str(ws),
            "worst_change_over_tolerance": worst}


def schemes_to_study_end(v_imp=200.0, theta_deg=15.0, n_total=2000, t_end=1.0e5,
                         workspace=None, threads=None, progress=False) -> dict:
    """The two opt-in schemes together (late phase and early stop, their defaults) against the
    full physics run to the study's end time (1e5 s), on one collision at low resolution: the
    final M_lr / M_target, b/a and c/a of both (compared with the late-phase tolerances, 5 % and
    0.05), the early-stopped run's end time and why, and the step ratio, which carries over to
    the reference run (every step scales as h, so with N^(-1/3), in both runs)."""
    import tempfile  # noqa: PLC0415

    from . import config as cfg  # noqa: PLC0415

    ws = workspace or tempfile.mkdtemp(prefix="pyexp-schemes-")
    result = {}
    for label, enabled in (("full", False), ("schemes", True)):
        config = cfg.from_dict({
            "impact": {"v_imp": v_imp, "theta_imp": theta_deg, "n_total": n_total},
            "output": {"t_end": t_end, "snapshots": 2},
            "late_phase": {"enabled": enabled}, "early_stop": {"enabled": enabled}})
        result[label] = _final_outcome_of_run(config, ws, f"{label} ({v_imp} m/s, {theta_deg} deg)",
                                              threads, progress)
    full, schemes = result["full"], result["schemes"]
    changes = _outcome_changes(full, schemes)
    worst = max(changes["m_lr_rel_change"] / 0.05, changes["b_a_change"] / 0.05,
                changes["c_a_change"] / 0.05)
    return dict(result, **changes, v_imp=v_imp, theta_imp=theta_deg, n_total=n_total,
                t_end=t_end, step_fraction=schemes["steps"] / max(full["steps"], 1),
                same_class=full["shape_class"] == schemes["shape_class"],
                worst_change_over_tolerance=worst if full["shape_class"] == schemes["shape_class"]
                else float("inf"), workspace=str(ws))


def gravity_eta_study(etas=(0.02, 0.05, 0.1), v_imp=200.0, theta_deg=15.0, n_total=2000,
                      t_end=2.0e4, workspace=None, threads=None, progress=False) -> dict:
    """What the gravity sub-cycling control costs in accuracy in a collision: the same run with
    gravity every step (the reference) and with the accuracy control at each ``gravity_eta``
    (gravity_max_every raised to 500 so that eta alone sets k). For each: tree evaluations,
    wall time, the drift of total energy (over |W| at t = 0) and of the angular momentum (over
    |L| at t = 0) from the run's conserved.csv, and the final M_lr / M_target, b/a and c/a
    against the reference's."""
    import tempfile  # noqa: PLC0415

    from . import config as cfg  # noqa: PLC0415
    from .simulation import run  # noqa: PLC0415

    ws = workspace or tempfile.mkdtemp(prefix="pyexp-gravity-eta-")
    rows = {}
    for label, numerics in [("every step", {"gravity_every": 1})] + [
            (f"eta {eta:g}", {"gravity_eta": eta, "gravity_max_every": 500}) for eta in etas]:
        config = cfg.from_dict({"impact": {"v_imp": v_imp, "theta_imp": theta_deg,
                                           "n_total": n_total},
                                "numerics": numerics, "output": {"t_end": t_end, "snapshots": 2}})
        r = run(config, ws, threads=threads, progress=progress, catalogue=False)
        log = np.genfromtxt(r.run_dir / "conserved.csv", delimiter=",", names=True, skip_header=1)
        energy = log["kinetic"] + log["internal"] + log["elastic"] + log["potential"]
        ang = np.stack([log["lx"], log["ly"], log["lz"]], axis=1)
        final = max(r.outcomes, key=lambda o: o["t"])
        rows[label] = {"run_id": r.run_id, "steps": r.steps, "wall_seconds": r.wall_seconds,
                       "energy_drift_over_w": float((energy[-1] - energy[0]) / abs(log["potential"][0])),
                       "angular_momentum_drift": float(np.linalg.norm(ang[-1] - ang[0])
                                                       / np.linalg.norm(ang[0])),
                       "m_lr_ratio": final["m_lr_ratio"], "b_a": final["b_a"], "c_a": final["c_a"],
                       "shape_class": final["shape_class"]}
    ref = rows["every step"]
    for row in rows.values():
        row["m_lr_change"] = abs(row["m_lr_ratio"] / ref["m_lr_ratio"] - 1.0)
        row["b_a_change"] = abs(row["b_a"] - ref["b_a"]) if row["b_a"] is not None and ref["b_a"] is not None else None
        row["c_a_change"] = abs(row["c_a"] - ref["c_a"]) if row["c_a"] is not None and ref["c_a"] is not None else None
    return {"rows": rows, "n_total": n_total, "t_end": t_end, "workspace": str(ws)}


#: name -> (function, the figure checked, its bound, description, slow)
PROBLEMS = {
    "momentum": (_momentum_problem, "force_rel", 1e-12,
                 "pair forces: total force / sum |f| in a random cube (round-off)", False),
    "elastic_wave": (elastic_wave_speed, "relative_error", 0.05,
                     "P-wave speed in a bar vs sqrt((K + 4/3 mu)/rho0)", False),
    "rigid_rotation": (rigid_rotation, "max_strain_rate_over_omega", 1e-8,
                       "strain rate of a rigidly spinning sphere (Bonet-Lok), over omega", False),
    "energy": (energy_oscillation, "max_energy_error_over_max_kinetic", 3e-2,
               "total energy error of a breathing sphere over its max kinetic energy", False),
    "kepler": (lambda: kepler_orbit(gravity_every=1), "max_separation_error_over_a", 5e-3,
               "two soft-basalt spheres on a Kepler orbit, gravity every step: separation error / a",
               False),
    "kepler_subcycled": (_kepler_default, "max_separation_error_over_a", 5e-3,
                         "two basalt spheres, default gravity sub-cycling: separation error / a", True),
    "gravity_subcycling": (gravity_subcycling_study, "max_separation_error_change_vs_k1", 1e-3,
                           "orbit error of gravity every k steps minus that of k = 1", True),
    "hydrostatic_fluid": (hydrostatic_sphere, "central_pressure_rel_error", 0.10,
                          "central pressure of a strengthless basalt sphere vs 2/3 pi G rho^2 R^2",
                          True),
    "hydrostatic_elastic": (lambda: hydrostatic_sphere(strength=True), "central_pressure_rel_error",
                            0.10, "central mean stress of an elastic basalt sphere vs Love's solution",
                            True),
    "slope_below": (lambda: block_on_slope(30.0), "fraction_of_free_slide", 0.02,
                    "block on a 30 deg slope (friction 40 deg): displacement / frictionless slide",
                    False),
    "slope_above": (lambda: _relative(block_on_slope(50.0), "displacement_m", "coulomb_displacement_m"),
                    "relative_error", 0.3,
                    "block on a 50 deg slope: displacement vs Coulomb sliding", False),
    "strain_rate_exponent": (strain_rate_dependence, "exponent_error", 0.1,
                             "fracture: failure-stress exponent vs Grady-Kipp 3/(m+3) = 0.25",
                             True),
    "approach_damage": (approach_damage, "max_damage", 0.01,
                        "largest damage when the bodies of a 50 m/s impact touch (should stay ~0)",
                        True),
    "column_collapse": (column_collapse, "slope_angle_excess_deg", 5.0,
                        "collapsed damaged column: final slope minus the friction angle (<= 0 ideal)",
                        True),
    "late_phase": (late_phase_comparison, "worst_change_over_tolerance", 1.0,
                   "late-phase scheme vs full physics on 3 collisions: largest change of M_lr "
                   "(5 %), b/a, c/a (0.05) over its tolerance", True),
    "schemes_to_end": (schemes_to_study_end, "worst_change_over_tolerance", 1.0,
                       "late phase + early stop vs full physics to 1e5 s (200 m/s, 15 deg): "
                       "largest change of M_lr (5 %), b/a, c/a (0.05) over its tolerance, "
                       "same class", True),
}


def _relative(fig, key, reference):
    return dict(fig, relative_error=fig[key] / fig[reference] - 1.0)
