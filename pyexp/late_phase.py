"""The late-phase scheme: a softer material once fragmentation has ended (opt-in).

Once nothing fractures any more, the elastic stiffness no longer matters for the outcome of a
reaccumulating collision, only that the rubble is nearly incompressible and frictional; the
time step, set by the P-wave speed, then grows by 1/sqrt(stiffness factor) when the material's
Tillotson A, B and shear modulus are scaled down (as Raducan & Jutzi 2022, PSJ 3, 128, do for
the late stage of crater formation). The criterion and its defaults are documented in
``pyexp.config.LatePhaseConfig``; the validation against the full physics is the
``late_phase`` and ``schemes_to_end`` problems of ``pyexp verify`` (docs/performance.md).

``LatePhase.check`` is called by the run loop at each of its check times and switches the state
once; ``soften`` does the switch at unchanged pressure (``pressure_preserving_density``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from . import remnants, sph
from .constants import G_NEWTON
from .eos import tillotson
from .materials import softened
from .schedule import reached

__all__ = ["LatePhase", "soften", "pressure_preserving_density", "bound_second_remnant",
           "rms_speed", "damaged_fraction"]


def rms_speed(state) -> float:
    """Mass-weighted rms speed in the centre-of-mass frame (m/s)."""
    v_cm = state.m @ state.v / state.m.sum()
    return float(np.sqrt(state.m @ ((state.v - v_cm) ** 2).sum(axis=1) / state.m.sum()))


def damaged_fraction(state, threshold: float) -> float:
    """Mass fraction with damage D above ``threshold``."""
    return float(state.m[state.damage > threshold].sum() / state.m.sum())


def bound_second_remnant(state, m_target, mass_limit):
    """The mass ratio M_2nd / M_target of a second remnant heavier than ``mass_limit`` M_target
    that is gravitationally bound to the largest (two-body energy of the friends-of-friends
    groups' centres of mass < 0), or None when there is none."""
    labels = remnants.friends_of_friends(state.x, remnants.LINKING_FACTOR * state.h, state.m)
    if labels.max(initial=0) < 1:
        return None
    m1, m2 = (float(state.m[labels == k].sum()) for k in (0, 1))
    if m2 < mass_limit * m_target:
        return None
    c = [np.average(state.x[labels == k], axis=0, weights=state.m[labels == k]) for k in (0, 1)]
    v = [np.average(state.v[labels == k], axis=0, weights=state.m[labels == k]) for k in (0, 1)]
    reduced = m1 * m2 / (m1 + m2)
    energy = 0.5 * reduced * float(np.sum((v[1] - v[0]) ** 2)) \
        - G_NEWTON * m1 * m2 / float(np.linalg.norm(c[1] - c[0]))
    return m2 / m_target if energy < 0.0 else None


#: compression-strain doublings allowed when bracketing a pressure (2^60: never reached by
#: a pressure the stiff material holds)
_BRACKET_DOUBLINGS = 60


def pressure_preserving_density(rho, u, stiff, soft, iterations=60):
    """Densities at which ``soft`` has the pressure ``stiff`` has at (rho, u), where that is
    positive (elsewhere rho itself). Softening at fixed density would drop the pressure, and
    with it the frictional strength mu p of the rubble, by the stiffness factor at once: a
    spinning merged pair then flew apart in the first steps. Bisection: the Tillotson pressure
    rises with density in compression."""
    rho = np.asarray(rho, dtype=float)
    u = np.asarray(u, dtype=float)
    target, _ = tillotson(rho, u, stiff)
    out = rho.copy()
    squeezed = target > 0.0
    if not squeezed.any():
        return out
    r, e, p_goal = rho[squeezed], u[squeezed], target[squeezed]
    lo = r.copy()
    hi = r.copy()
    for _ in range(_BRACKET_DOUBLINGS):    # widen until the soft pressure reaches the goal
        short = tillotson(hi, e, soft)[0] < p_goal
        if not short.any():
            break
        hi[short] = soft.rho0 + 2.0 * (hi[short] - soft.rho0) + 1e-3 * soft.rho0
    else:
        raise RuntimeError(f"pressure_preserving_density: {int(short.sum())} particles' "
                           f"pressures (up to {p_goal[short].max():.3e} Pa) not reached by "
                           f"{soft.name} below rho = {hi[short].max():.1f} kg m^-3")
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = tillotson(mid, e, soft)[0] < p_goal
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    out[squeezed] = 0.5 * (lo + hi)
    return out


def soften(state, late_phase) -> dict:
    """Switches ``state`` to the late-phase scheme (pyexp.config.LatePhaseConfig): every
    material softened by its stiffness factor at unchanged pressure (the density of compressed
    particles raised to match, ``pressure_preserving_density``), fracture off, derivatives
    recomputed. Returns what was switched (also kept in ``state.info["late_phase"]``)."""
    soft = tuple(softened(m, late_phase.stiffness_factor) for m in state.materials)
    rho_before = state.rho.copy()
    for slot, (stiff, weak) in enumerate(zip(state.materials, soft), start=1):
        on = state.mat == slot
        state.rho[on] = pressure_preserving_density(state.rho[on], state.u[on], stiff, weak)
    state.materials = soft
    state.numerics = replace(state.numerics, fracture=False)
    sph.derivatives(state)
    info = {"t_switch": state.t, "steps_at_switch": state.steps,
            "stiffness_factor": late_phase.stiffness_factor,
            "damaged_fraction": damaged_fraction(state, late_phase.damaged_threshold),
            "rms_speed_m_s": rms_speed(state),
            "max_density_change": float(np.max(state.rho / rho_before - 1.0, initial=0.0))}
    state.info["late_phase"] = info
    return info


class LatePhase:
    """The switch criterion of ``config`` (pyexp.config.LatePhaseConfig) for one run: contact
    at ``t_contact`` (s), accretion time ``t_acc`` (s), target mass ``m_target`` (kg)."""

    def __init__(self, config, t_contact: float, t_acc: float, m_target: float):
        self.config, self.t_contact, self.t_acc, self.m_target = config, t_contact, t_acc, m_target

    def check(self, state):
        """At a check time: records the damaged fraction in ``state.info["late_phase_watch"]``
        (it travels with the checkpoint) and switches the state once the criterion holds.
        Returns the switch's record, or None."""
        lp = self.config
        if "late_phase" in state.info:
            return None
        watch = state.info.setdefault("late_phase_watch", {})
        fraction = damaged_fraction(state, lp.damaged_threshold)
        previous = watch.get("damaged_fraction")
        watch.update(t=state.t, damaged_fraction=fraction)
        if previous is None or not reached(self.t_contact + lp.min_time_t_acc * self.t_acc, state.t):
            return None
        # bulk sound speed of the softened materials at rest, sqrt(f A / rho0) (Tillotson)
        c_soft = math.sqrt(lp.stiffness_factor * min(m.bulk_a / m.rho0 for m in state.materials))
        if fraction - previous < lp.damage_growth_tolerance and \
                rms_speed(state) < lp.mach_limit * c_soft and \
                bound_second_remnant(state, self.m_target, lp.second_remnant_limit) is None:
            return soften(state, lp)
        return None

    def scheme(self, info) -> str:
        """The run.json ``scheme`` after the switch ``info``."""
        return (f"late phase: stiffness x{self.config.stiffness_factor:g}, fracture off "
                f"from t = {info['t_switch']:.0f} s")
