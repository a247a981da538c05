"""Impact speeds and collision probabilities of orbit pairs (pyexp.velocities and the kernel
fortran/impact_speeds.f90) against analytic cases and an independent Monte Carlo of bodies on
the same orbits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyexp import velocities as vel

AU, GM = vel.AU, vel.GM_SUN


def _pair(o1, o2, **kw):
    a, e, i = (np.array([o1[k], o2[k]]) for k in range(3))
    p, u, h = vel.pair_speeds(a, e, i, [0], [1], **kw)
    return p[0], u[0], h


@pytest.mark.parametrize("gamma_deg", [2.0, 10.0, 30.0, 90.0, 150.0])
@pytest.mark.parametrize("flat_first", [True, False])
def test_circular_orbits_of_one_radius_cross_at_2_vk_sin_half_gamma(gamma_deg, flat_first):
    # one orbit (almost) in the reference plane: the mutual inclination is gamma at every node;
    # both orders, so that a retrograde orbit (gamma > 90 deg) sits in either slot
    flat, tilted = (AU, 1e-5, 1e-7), (AU, 2e-5, math.radians(gamma_deg))
    p, u, _ = _pair(flat, tilted) if flat_first else _pair(tilted, flat)
    v_k = math.sqrt(GM / AU)
    assert u == pytest.approx(2 * v_k * math.sin(math.radians(gamma_deg) / 2), rel=1e-4)
    assert p > 0


@pytest.mark.parametrize("a2_au, e2", [(1.5, 0.4), (2.0, 0.6), (0.8, 0.3)])
def test_coplanar_eccentric_orbit_against_a_circular_one_follows_vis_viva_and_the_flight_path_angle(a2_au, e2):
    r0 = AU
    p, u, _ = _pair((r0, 1e-7, 1e-7), (a2_au * AU, e2, 2e-7))
    v1 = math.sqrt(GM / r0)
    v2 = math.sqrt(GM * (2 / r0 - 1 / (a2_au * AU)))                  # vis-viva
    cos_fpa = math.sqrt(GM * a2_au * AU * (1 - e2 ** 2)) / (r0 * v2)  # h / (r v)
    expected = math.sqrt(v1 ** 2 + v2 ** 2 - 2 * v1 * v2 * cos_fpa)
    assert u == pytest.approx(expected, rel=1e-5)


def test_orbits_that_do_not_cross_have_no_collisions():
    p, u, h = _pair((2.0 * AU, 0.05, 0.1), (3.0 * AU, 0.05, 0.1))
    assert p == 0.0 and u == 0.0 and h.sum() == 0.0


def test_more_gauss_points_change_nothing_that_matters():
    o1, o2 = (2.5 * AU, 0.15, 0.10), (2.7 * AU, 0.20, 0.22)
    p32, u32, _ = _pair(o1, o2, n_nodes=32)
    p64, u64, _ = _pair(o1, o2, n_nodes=64)
    # P_i ~ 1e-32 m^-2 s^-1: compared as ratios (approx's absolute tolerance would pass anything)
    assert p32 / p64 == pytest.approx(1.0, rel=1e-4) and u32 == pytest.approx(u64, rel=1e-4)


# --- an independent Monte Carlo: bodies on the orbits at random angles, pairs found close ----

def _bodies(a, e, inc, n, rng):
    """Positions and velocities of n bodies on the orbit (a, e, inc) at uniform mean anomaly,
    argument of perihelion and node (Kepler's equation by Newton's method)."""
    mean = rng.uniform(0, 2 * np.pi, n)
    ecc = mean.copy()
    for _ in range(30):
        ecc -= (ecc - e * np.sin(ecc) - mean) / (1 - e * np.cos(ecc))
    x_p, y_p = a * (np.cos(ecc) - e), a * math.sqrt(1 - e * e) * np.sin(ecc)
    r = a * (1 - e * np.cos(ecc))
    rate = math.sqrt(GM / a) / r * a                      # dE/dt * a = n a^2 / r
    vx_p, vy_p = -rate * np.sin(ecc), rate * math.sqrt(1 - e * e) * np.cos(ecc)
    w, node = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n)

    def rotate(px, py):
        cw, sw, cn, sn, ci, si = np.cos(w), np.sin(w), np.cos(node), np.sin(node), math.cos(inc), math.sin(inc)
        x = (cn * cw - sn * sw * ci) * px + (-cn * sw - sn * cw * ci) * py
        y = (sn * cw + cn * sw * ci) * px + (-sn * sw + cn * cw * ci) * py
        z = (sw * si) * px + (cw * si) * py
        return np.column_stack([x, y, z])

    return rotate(x_p, y_p), rotate(vx_p, vy_p)


def _close_pairs(x1, x2, d):
    pairs = cKDTree(x1).query_ball_tree(cKDTree(x2), d)
    i = np.repeat(np.arange(len(pairs)), [len(p) for p in pairs])
    j = np.concatenate([np.asarray(p, dtype=int) for p in pairs]) if i.size else np.zeros(0, int)
    return i, j


@pytest.mark.parametrize("o1, o2", [
    ((2.5 * AU, 0.15, 0.10), (2.7 * AU, 0.20, 0.22)),     # two main-belt orbits
    ((2.7 * AU, 0.20, 2.5), (2.5 * AU, 0.15, 0.10)),      # a retrograde orbit in the first slot
])
def test_collision_probability_and_mean_speed_against_a_monte_carlo_of_the_same_pair(o1, o2):
    p, u, _ = _pair(o1, o2)
    rng = np.random.default_rng(11)
    n, d = 400_000, 0.01 * AU
    x1, v1 = _bodies(*o1, n, rng)
    x2, v2 = _bodies(*o2, n, rng)
    i, j = _close_pairs(x1, x2, d)
    speeds = np.linalg.norm(v1[i] - v2[j], axis=1)
    # rate per unit cross-section = <U 1(|x1 - x2| < d)> / (4/3 pi d^3) over independent bodies
    p_mc = speeds.sum() / (n * n * 4.0 / 3.0 * math.pi * d ** 3)
    rel_error = 1.0 / math.sqrt(i.size)
    assert i.size > 5_000
    # as a ratio: P_i ~ 1e-32 m^-2 s^-1 is below approx's default absolute tolerance
    assert p / p_mc == pytest.approx(1.0, rel=max(0.03, 4 * rel_error))
    assert u == pytest.approx((speeds ** 2).sum() / speeds.sum(), rel=0.02)


def test_synthetic_population_mean_speed_against_an_independent_sampling_estimate():
    a, e, inc = vel.synthetic_population(60, 0.15, 0.13, seed=3)
    assert np.sqrt(np.mean(e ** 2)) == pytest.approx(0.15, rel=0.25)
    dist = vel.population_speeds(a, e, inc)
    assert dist.n_pairs == 60 * 59 // 2
    assert dist.density.sum() * (dist.edges[1] - dist.edges[0]) + dist.above == pytest.approx(1.0)
    # the same population sampled directly: bodies at random angles on every orbit, the
    # collision-weighted mean of the speeds of close pairs of bodies on different orbits
    rng = np.random.default_rng(5)
    per_orbit, d = 12_000, 0.03 * AU
    xs, vs, owner = [], [], []
    for k in range(a.size):
        x, v = _bodies(a[k], e[k], inc[k], per_orbit, rng)
        xs.append(x), vs.append(v), owner.append(np.full(per_orbit, k))
    x, v, owner = np.vstack(xs), np.vstack(vs), np.concatenate(owner)
    tree = cKDTree(x)
    pairs = tree.query_pairs(d, output_type="ndarray")
    pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
    speeds = np.linalg.norm(v[pairs[:, 0]] - v[pairs[:, 1]], axis=1)
    assert pairs.shape[0] > 20_000
    assert dist.mean == pytest.approx((speeds ** 2).sum() / speeds.sum(), rel=0.03)
    # and the fraction below 2 km/s, from the histogram, against the sampled one (weighted by U)
    below = speeds[speeds < 2000.0].sum() / speeds.sum()
    assert dist.probability_below(2000.0) == pytest.approx(below, abs=0.02)


@pytest.mark.parametrize("orbits, message", [
    (([AU, AU], [0.1, 1.0], [0.1, 0.1]), "e = 1.0"),
    (([AU, -AU], [0.1, 0.1], [0.1, 0.1]), "a = "),
    (([AU, AU], [0.1, 0.2], [0.0, 0.0]), "both inclinations are 0"),
    (([AU, AU], [0.1, 0.2], [0.0, math.pi]), "both inclinations are 0"),
    (([AU, AU], [0.1, 0.2], [0.1, 4.0]), "i = 4.0"),
])
def test_bad_orbits_are_refused_naming_the_value(orbits, message):
    with pytest.raises(ValueError, match=message):
        vel.pair_speeds(*[np.array(x) for x in orbits], [0], [1])


def test_parse_synthetic():
    assert vel.parse_synthetic("e=0.15,i=0.13") == {"e": 0.15, "i": 0.13}
    for bad in ("e=0.15", "e=x,i=1", "q=1,i=1", "e=-1,i=0.1", "e=0.1,e=0.2,i=0.1", "e=1.5,i=0.1",
                "e=0.1,i=2"):
        with pytest.raises(ValueError, match="--synthetic"):
            vel.parse_synthetic(bad)


def test_degenerate_pairs_are_counted():
    a = np.array([AU, AU, 2 * AU])
    e = np.array([0.0, 0.0, 0.1])
    inc = np.array([0.1, 0.2, 0.3])
    assert vel.degenerate_pairs(a, e, inc, np.array([0, 0, 1]), np.array([1, 2, 2])) == 1
    for bad in (1, vel.MAX_GAUSS_NODES + 1):
        with pytest.raises(ValueError, match="n_nodes"):
            vel.pair_speeds(a, e, inc, [0], [2], n_nodes=bad)
