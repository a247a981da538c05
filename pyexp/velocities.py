"""Mutual impact speeds of a population of heliocentric orbits (SI units).

For every pair of orbits the compiled kernel (``fortran/impact_speeds.f90``) integrates the
intrinsic collision probability P_i (m^-2 s^-1) and the distribution of the impact speed at
orbit crossing, averaged over the nodes, perihelion arguments and mean anomalies (uniform: the
precession of the angles), by the spatial-density method of Kessler 1981 (Icarus 48, 39). Its
assumptions are those of the Opik-Wetherill averaging that Bottke et al. 1994 (Icarus 107, 255)
apply to the main belt; it is followed here because the averaged densities make the pair
integral a smooth two-dimensional one (after the substitutions in the kernel's header), so that
a million pairs take seconds, where Kobayashi & Ida 2001's approach (Icarus 153, 416) samples
the crossing geometry. The speed is the relative speed far from the two bodies (their mutual
gravity is not in it; ``pyexp.odds`` adds it).

P_i is the collision rate per unit of collisional cross-section pi (R_1 + R_2)^2 (rate = P_i pi
(R_1 + R_2)^2). Wetherill 1967 and Bottke et al. 1994 write the rate as P_i (R_1 + R_2)^2, so
their P_i is pi times this one: ``SpeedDistribution.as_dict`` gives both.

The population's speed distribution is the sum of the pairs' distributions, each weighted by
its P_i (a pair that collides more often counts more), normalised to one. Pairs with exactly
equal perihelia, aphelia or inclinations (duplicate orbits, two circular orbits of one radius)
have an infinite P_i in this model; their quadrature values are finite but depend on the
number of points, so they are counted and reported (``n_degenerate``). Populations are given
as arrays (a m, e, i rad), from orbit files (``pyexp.orbits``) or ``synthetic_population``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

from .orbits import AU, GM_SUN      # one definition of each, with its source, in pyexp.orbits

__all__ = ["GM_SUN", "AU", "SpeedDistribution", "synthetic_population", "pair_speeds",
           "population_speeds", "parse_synthetic", "DEFAULT_A_RANGE_AU", "GAUSS_NODES", "U_MAX", "N_BINS",
           "MAX_E_RMS", "MAX_I_RMS", "degenerate_pairs",
           "PAIRS_PER_CALL"]

#: semimajor axes of a synthetic main belt (AU): uniform between the 4:1 and 2:1 resonances
#: with Jupiter (Kirkwood gaps at 2.06 and 3.28 AU), the belt's inner and outer edges
DEFAULT_A_RANGE_AU = (2.06, 3.28)
#: Gauss-Legendre points per dimension of the pair integral: P_i and the mean speed of the
#: test pairs change by < 1e-4 from 32 to 64 points (tests/test_velocities.py)
GAUSS_NODES = 32
#: the most points allowed: the cost per pair grows as the square of the points, so 1024 is
#: ~1000 times the default's (which has converged to 1e-4), and the Fortran kernel keeps its
#: node arrays on the stack, where millions of points would overflow it
MAX_GAUSS_NODES = 1024
#: the speed histogram: N_BINS bins of 5 m/s up to U_MAX (m/s), fine against the 25 m/s cells
#: of the atlas; main-belt speeds beyond 20 km/s are rare (their share is reported, ``above``)
U_MAX = 2.0e4
N_BINS = 4000
#: sin(i) below which an orbit counts as lying in the reference plane
COPLANAR_SIN = 1e-12
#: pairs per call into the kernel (the progress bar advances per call)
PAIRS_PER_CALL = 20_000


@dataclass
class SpeedDistribution:
    """A collision-weighted impact-speed distribution: ``density`` (s/m) on the bins of
    ``edges`` (m/s), ``above`` the fraction beyond the last edge; ``mean`` (m/s) and
    ``mean_p_i`` (m^-2 s^-1, over the pairs) and the pairs it rests on."""

    edges: np.ndarray
    density: np.ndarray
    above: float
    mean: float
    mean_p_i: float
    n_pairs: int
    n_crossing: int
    label: str = ""
    params: dict = field(default_factory=dict)
    n_degenerate: int = 0

    def probability_below(self, speed: float) -> float:
        """P(U < speed), from the histogram (linear within a bin)."""
        if speed <= self.edges[0]:
            return 0.0
        widths = np.diff(self.edges)
        cumulative = np.concatenate([[0.0], np.cumsum(self.density * widths)])
        if speed >= self.edges[-1]:
            return float(cumulative[-1])
        return float(np.interp(speed, self.edges, cumulative))

    def quantile(self, q: float) -> float:
        """The speed (m/s) below which a fraction q of the collisions fall (inf beyond the
        histogram)."""
        widths = np.diff(self.edges)
        cumulative = np.concatenate([[0.0], np.cumsum(self.density * widths)])
        if q > cumulative[-1]:
            return math.inf
        return float(np.interp(q, cumulative, self.edges))

    def as_dict(self) -> dict:
        return {"label": self.label, "params": self.params, "mean_m_s": self.mean,
                "mean_p_i_m2_s": self.mean_p_i,
                "mean_p_i_km2_yr": self.mean_p_i * 1e6 * 3.15576e7,
                # Wetherill / Bottke's convention: rate = P_i (R_1 + R_2)^2
                "mean_p_i_bottke_km2_yr": math.pi * self.mean_p_i * 1e6 * 3.15576e7,
                "n_pairs": self.n_pairs, "n_crossing": self.n_crossing,
                "n_degenerate": self.n_degenerate,
                "fraction_above_m_s": {"speed": float(self.edges[-1]), "fraction": self.above},
                "edges_m_s": self.edges.tolist(), "density_s_m": self.density.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "SpeedDistribution":
        return cls(np.asarray(d["edges_m_s"], float), np.asarray(d["density_s_m"], float),
                   float(d["fraction_above_m_s"]["fraction"]), float(d["mean_m_s"]),
                   float(d["mean_p_i_m2_s"]), int(d["n_pairs"]), int(d["n_crossing"]),
                   d.get("label", ""), d.get("params", {}), int(d.get("n_degenerate", 0)))


def _check_orbits(a, e, inc):
    a, e, inc = (np.ascontiguousarray(x, dtype=np.float64) for x in (a, e, inc))
    if not (a.shape == e.shape == inc.shape) or a.ndim != 1:
        raise ValueError(f"a, e and i must be 1-d arrays of one length (got {a.shape}, {e.shape}, "
                         f"{inc.shape})")
    for name, values, ok in (("a", a, a > 0), ("e", e, (e >= 0) & (e < 1)),
                             ("i", inc, (inc >= 0) & (inc <= math.pi))):
        bad = np.flatnonzero(~(ok & np.isfinite(values)))
        if bad.size:
            raise ValueError(f"orbit {bad[0]}: {name} = {float(values[bad[0]])!r} is outside its range "
                             "(a > 0 m, 0 <= e < 1, 0 <= i <= pi rad)")
    return a, e, inc


#: the largest rms e and i (rad) of a synthetic population: beyond them more than 1 % of the
#: Rayleigh draws would exceed e = 1 or i = pi / 2 and be redrawn, and the population's rms would
#: fall visibly short of the one asked for (P(x > limit) = exp(-limit^2 / rms^2) = 0.01)
MAX_E_RMS = 1.0 / math.sqrt(math.log(100.0))
MAX_I_RMS = 0.5 * math.pi / math.sqrt(math.log(100.0))


def synthetic_population(n: int, e_rms: float, i_rms: float, a_range_au=DEFAULT_A_RANGE_AU,
                         seed: int = 0):
    """(a m, e, i rad) of ``n`` orbits: a uniform in ``a_range_au``, e and i Rayleigh-distributed
    with the given root-mean-square values (i in rad; scale rms / sqrt(2)), redrawn where e >= 1
    or i > pi / 2 (rms values above MAX_E_RMS, MAX_I_RMS are refused)."""
    if int(n) != n or n < 2:
        raise ValueError(f"n = {n!r} orbits: at least 2 are needed for a pair")
    for name, value, limit in (("e_rms", e_rms, MAX_E_RMS), ("i_rms", i_rms, MAX_I_RMS)):
        if not (math.isfinite(value) and 0 < value <= limit):
            raise ValueError(f"{name} = {value!r} must be > 0 and <= {limit:.3f} (beyond, over 1 % "
                             "of the Rayleigh draws would be cut at e = 1 or i = pi/2)")
    lo, hi = a_range_au
    if not (0 < lo < hi):
        raise ValueError(f"a range {a_range_au!r} AU must be 0 < a_min < a_max")
    rng = np.random.default_rng(seed)
    a = rng.uniform(lo, hi, n) * AU

    def rayleigh(rms, limit):
        x = rng.rayleigh(rms / math.sqrt(2.0), n)
        while (bad := x >= limit).any():
            x[bad] = rng.rayleigh(rms / math.sqrt(2.0), int(bad.sum()))
        return x

    return a, rayleigh(e_rms, 1.0), rayleigh(i_rms, 0.5 * math.pi)


def parse_synthetic(text: str) -> dict:
    """'e=0.15,i=0.13' (rms e, rms i in rad) as {"e": 0.15, "i": 0.13}; ValueError naming what
    is wrong."""
    out = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or key not in ("e", "i"):
            raise ValueError(f"--synthetic {text!r}: each part must be e=RMS or i=RMS (i in rad)")
        if key in out:
            raise ValueError(f"--synthetic {text!r}: {key} is given twice")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"--synthetic {text!r}: {key} = {value!r} is not a number") from None
        limit = MAX_E_RMS if key == "e" else MAX_I_RMS
        if not (math.isfinite(out[key]) and 0 < out[key] <= limit):
            raise ValueError(f"--synthetic {text!r}: {key} must be > 0 and <= {limit:.3f} (beyond, "
                             "over 1 % of the Rayleigh draws would be cut at e = 1 or i = pi/2)")
    if set(out) != {"e", "i"}:
        raise ValueError(f"--synthetic {text!r} needs both e=RMS and i=RMS")
    return out


def pair_speeds(a, e, inc, k1, k2, n_nodes: int = GAUSS_NODES, u_max: float = U_MAX,
                n_bins: int = N_BINS, progress: bool = False):
    """(P_i m^-2 s^-1, mean impact speed m/s, summed histogram) of the orbit pairs (k1, k2)
    (0-based indices into a, e, inc); the histogram has ``n_bins`` bins on [0, u_max) m/s and
    a last entry for the part above, in units of P_i."""
    from .sph import kernels  # noqa: PLC0415

    a, e, inc = _check_orbits(a, e, inc)
    k1, k2 = np.asarray(k1, dtype=np.int64), np.asarray(k2, dtype=np.int64)
    if k1.shape != k2.shape or (k1.size and (min(k1.min(), k2.min()) < 0 or
                                             max(k1.max(), k2.max()) >= a.size)):
        raise ValueError(f"pair indices must lie in 0..{a.size - 1}")
    # both orbits in the reference plane (i = 0 or pi: prograde or retrograde): the model's
    # densities are both flat sheets and P_i is infinite
    both_flat = (np.sin(inc[k1]) < COPLANAR_SIN) & (np.sin(inc[k2]) < COPLANAR_SIN)
    if both_flat.any():
        j = int(np.flatnonzero(both_flat)[0])
        raise ValueError(f"pair {j} (orbits {k1[j]}, {k2[j]}): both inclinations are 0 (or pi), so "
                         "the orbits are coplanar and the collision probability of the model is infinite")
    if not (int(n_nodes) == n_nodes and 2 <= n_nodes <= MAX_GAUSS_NODES):
        raise ValueError(f"n_nodes = {n_nodes!r} Gauss-Legendre points must be an integer from 2 "
                         f"to {MAX_GAUSS_NODES} (velocities.MAX_GAUSS_NODES)")
    api = kernels()
    p_i = np.empty(k1.size)
    u_mean = np.empty(k1.size)
    hist = np.zeros(n_bins + 1)
    bar = None
    if progress:
        from tqdm import tqdm  # noqa: PLC0415

        bar = tqdm(total=k1.size, desc="pairs", unit="pair", file=sys.stderr, unit_scale=True)
    for start in range(0, k1.size, PAIRS_PER_CALL):
        stop = min(start + PAIRS_PER_CALL, k1.size)
        p, u, h, ierr = api.impact_pair_speeds(
            a, e, inc, (k1[start:stop] + 1).astype(np.int32), (k2[start:stop] + 1).astype(np.int32),
            GM_SUN, int(n_nodes), int(n_bins), float(u_max))
        if ierr:
            raise RuntimeError(f"impact_pair_speeds failed (code {ierr}: "
                               f"{'GSL' if ierr == 1 else 'bad arguments'})")
        p_i[start:stop], u_mean[start:stop] = p, u
        hist += h
        if bar is not None:
            bar.update(stop - start)
    if bar is not None:
        bar.close()
    return p_i, u_mean, hist


def degenerate_pairs(a, e, inc, k1, k2) -> int:
    """How many pairs have exactly equal perihelia, aphelia or sin(i) (P_i infinite in the
    model; see the module docstring)."""
    q, big_q, s = a * (1 - e), a * (1 + e), np.sin(inc)
    return int(((q[k1] == q[k2]) | (big_q[k1] == big_q[k2]) | (s[k1] == s[k2])).sum())


def population_speeds(a, e, inc, max_pairs: int = 1_000_000, seed: int = 0,
                      n_nodes: int = GAUSS_NODES, u_max: float = U_MAX, n_bins: int = N_BINS,
                      progress: bool = False, label: str = "", params=None) -> SpeedDistribution:
    """The collision-weighted impact-speed distribution of a population: every pair of its
    orbits, or ``max_pairs`` pairs of two different orbits drawn at random (with replacement,
    in either order) where there are more."""
    a, e, inc = _check_orbits(a, e, inc)
    n = a.size
    if n < 2:
        raise ValueError(f"a population of {n} orbits has no pair")
    if int(max_pairs) != max_pairs or max_pairs < 1:
        raise ValueError(f"max_pairs = {max_pairs!r} must be an integer >= 1")
    total = n * (n - 1) // 2
    if total <= max_pairs:
        k1, k2 = np.triu_indices(n, 1)
    else:
        rng = np.random.default_rng(seed)
        k1 = rng.integers(0, n, int(max_pairs) * 2)
        k2 = rng.integers(0, n, int(max_pairs) * 2)
        keep = k1 != k2
        k1, k2 = k1[keep][:int(max_pairs)], k2[keep][:int(max_pairs)]
    p_i, u_mean, hist = pair_speeds(a, e, inc, k1, k2, n_nodes, u_max, n_bins, progress)
    weight = p_i.sum()
    if not weight > 0:
        raise ValueError("no pair of these orbits crosses: there is no impact-speed distribution")
    edges = np.linspace(0.0, u_max, n_bins + 1)
    density = hist[:-1] / weight / np.diff(edges)
    return SpeedDistribution(edges, density, float(hist[-1] / weight),
                             float((p_i * u_mean).sum() / weight), float(p_i.mean()), int(k1.size),
                             int((p_i > 0).sum()), label, dict(params or {}),
                             degenerate_pairs(a, e, inc, k1, k2))
