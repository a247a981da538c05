"""When a run stops its Fortran chunk: the output and event schedule of one collision run.

A run advances in chunks of at most ``output.chunk_steps`` steps, and a chunk also ends exactly
at the next event (the integrator shortens the last step so that t lands on it, see
``fortran/integrator.f90``): a snapshot or outcome time, a check of the early stop or of the
late-phase switch, the moment the bodies' kernels first overlap, and t_end. Because chunk
boundaries depend only on the schedule, a resumed run stops at the same steps and times as an
uninterrupted one.

Times are floats that the integrator lands on exactly; one relative tolerance,
``TIME_TOLERANCE``, decides whether a time has been reached, so that an output time and a check
time computed another way (t_contact + k * 0.25 t_acc against t_contact + t_acc, say) that
differ by round-off are the same time, and no sliver of a chunk is run between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

__all__ = ["TIME_TOLERANCE", "reached", "at", "check_times", "Schedule"]

#: relative tolerance (of max(|t|, 1 s)) within which two simulated times are the same time
TIME_TOLERANCE = 1e-12


def _slack(t: float) -> float:
    return TIME_TOLERANCE * max(abs(t), 1.0)


def reached(event: float, t: float) -> bool:
    """Whether the simulated time ``t`` (s) has reached ``event`` (s)."""
    return event <= t + _slack(t)


def at(event: float, t: float) -> bool:
    """Whether ``t`` is the time ``event`` (both s), within the tolerance."""
    return abs(t - event) <= _slack(event)


def check_times(start: float, every: float, end: float) -> tuple:
    """start + k every (s) for k = 1, 2, ... short of ``end``."""
    times, k = [], 1
    while not reached(end, start + k * every):
        times.append(start + k * every)
        k += 1
    return tuple(times)


@dataclass(frozen=True)
class Schedule:
    """Every time (s) at which something is done, by kind. ``contact`` is None when the bodies
    start within reach of each other's kernels (or meet after t_end)."""

    t_end: float
    snapshots: tuple = ()
    outcomes: tuple = ()
    early_stop_checks: tuple = ()
    late_phase_checks: tuple = ()
    contact: float | None = None

    @cached_property                 # asked for after every chunk: sorted once
    def events(self) -> tuple:
        times = set(self.snapshots) | set(self.outcomes) | set(self.early_stop_checks) \
            | set(self.late_phase_checks) | {self.t_end}
        if self.contact is not None:
            times.add(self.contact)
        return tuple(sorted(times))

    def next_event(self, t: float) -> float:
        """The first event after ``t`` (t_end once all others are reached)."""
        return next((e for e in self.events if not reached(e, t)), self.t_end)

    def finished(self, t: float) -> bool:
        return reached(self.t_end, t)

    def due(self, times, t: float) -> list:
        """The indices of ``times`` reached by ``t``."""
        return [k for k, e in enumerate(times) if reached(e, t)]

    def is_early_stop_check(self, t: float) -> bool:
        return any(at(c, t) for c in self.early_stop_checks)

    def is_late_phase_check(self, t: float) -> bool:
        return any(at(c, t) for c in self.late_phase_checks)
