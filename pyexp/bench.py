"""Throughput benchmark of the kernels (DESIGN.md, "Benchmark output").

Two touching 50 km basalt spheres (jittered lattices, approaching at 100 m/s so that the
viscosity branch is exercised) are advanced with the full physics step: SPH with strength,
Eqs. (1)-(4), (6), (8)-(11), Weibull flaws and damage growth (Eq. 12), yield and friction
(Eqs. 13-14), and self-gravity (Eq. 7) by the tree, amortised as a run uses it (the default
sub-cycling). The ``physics`` list says what was measured, so figures from different versions are
not confused.
Figures: particle-steps per second (total and per thread), simulated seconds per wall-clock
second, seconds per step by phase (gravity amortised), mean neighbours inside the kernel support,
one tree evaluation's build and walk times and interactions per second, the Python work a run
does between chunks (finite check and conserved-quantity row, per step at the default chunk
length), peak RSS and bytes per particle, and the reference run's projected wall time.
The CPU time the hypervisor took from this virtual machine during each timed repetition (the
"steal" of /proc/stat) is recorded with it, and each rate also scaled to what it would have
been had the host run all the threads' CPUs: on a shared host two busy threads can lose a
large part of a CPU to other tenants (seen here: 0.46 and 0.98 CPUs in single blocks of
15-30 s), and the wall-clock parallel efficiency then says more about the host than about the
code. The steal is the whole machine's, all attributed to the benchmark's threads: with fewer
threads than CPUs, steal on a CPU the benchmark does not use over-corrects its rate.
``main_table`` measures every (N, threads) in a fresh process, so that each peak RSS is that
configuration's own.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

from . import flaws, gravity, lattice, sph
from .config import OutputConfig
from .simulation import _conserved_row, _first_non_finite

__all__ = ["benchmark", "main_table", "pooled", "host_steal_seconds", "paired_efficiency",
           "parallel_efficiency_on_cpus_given", "ab_compare"]

PHYSICS = ["sph", "strength", "fracture", "friction", "self-gravity"]

#: the study's reference run (Sugiura et al. 2018, Sect. 3): 1e5 particles followed for 1e5 s
REFERENCE_PARTICLES = 100_000
REFERENCE_SIMULATED_SECONDS = 1.0e5

#: the kernel's CPU accounting (proc(5): the first line sums all CPUs, in clock ticks)
_PROC_STAT = "/proc/stat"


def host_steal_seconds() -> float | None:
    """CPU-seconds the hypervisor has taken from this machine's virtual CPUs since boot, all
    CPUs together (the 8th value of the "cpu" line of /proc/stat, proc(5)), or None where the
    kernel does not report it (not Linux, or an old kernel)."""
    try:
        with open(_PROC_STAT) as f:
            fields = f.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def _rate_on_cpus_given(rate: float, threads: int, steal_cpus: float | None) -> float | None:
    """The rate had the host run all ``threads`` CPUs: ``rate`` x threads / (threads - steal).
    None where steal is unknown or took as many CPUs as there were threads (nothing ran then:
    with one thread the steal may fall on the other, idle-but-for-the-shell CPU)."""
    if steal_cpus is None or steal_cpus >= threads:
        return None
    return rate * threads / (threads - max(steal_cpus, 0.0))


def _colliding_spheres(n: int, radius: float, seed: int):
    """The benchmark's bodies: two touching basalt spheres (jittered lattices) with Weibull
    flaws, approaching at 100 m/s with a little noise on the velocities."""
    state = lattice.two_spheres_in_contact(n, radius=radius, jitter=0.2, seed=seed)
    material = state.materials[0]
    volume = 4.0 / 3.0 * np.pi * radius**3
    state.set_flaws(flaws.concatenate([
        flaws.seed_flaws(int(np.count_nonzero(state.body == b)), volume, material.weibull_k,
                         material.weibull_m, seed + b) for b in (0, 1)]))
    rng = np.random.default_rng(seed)
    state.v[:, 0] = np.where(state.body == 0, 50.0, -50.0)
    state.v += rng.normal(0.0, 0.1, state.v.shape)
    return state


def _warmed_up(n: int, threads: int, radius: float, seed: int):
    """The benchmark's bodies on ``threads`` threads after their first lists, derivatives and
    gravity evaluation (none of it timed), and one step timed: (state, the first derivatives'
    info, that step's statistics, its wall seconds)."""
    sph.set_threads(threads)
    state = _colliding_spheres(n, radius, seed)
    sph.kernels().invalidate_neighbours()
    info = sph.derivatives(state)
    sph.advance(state, 1)
    t0 = time.perf_counter()
    warm = sph.advance(state, 1)
    return state, info, warm, time.perf_counter() - t0


def _gravity_interval(state, dt: float) -> int:
    """Steps between two tree evaluations at step dt, as the integrator's accuracy control sets
    it (or the fixed gravity_every)."""
    numerics = state.numerics
    if numerics.gravity_every > 0:
        return int(numerics.gravity_every)
    g_max = float(np.sqrt((state.grav**2).sum(axis=1).max()))
    return int(min(numerics.gravity_max_every,
                   max(1.0, numerics.gravity_eta * np.sqrt(state.h / g_max) / dt)))


def benchmark(n: int, threads: int, steps: int | None = None, target_seconds: float = 4.0,
              radius: float = 50e3, seed: int = 0, repeats: int = 3) -> dict:
    """Measures one (n, threads) point; ``steps`` defaults to what fits in ~target_seconds.

    The timed block of ``steps`` steps is repeated ``repeats`` times and the median rate
    reported (this machine shares its cores: single timings of the same code scatter by tens
    of per cent); all repetitions' rates are in ``rates``, phases are averaged over all steps."""
    if n < 100:
        raise ValueError(f"n = {n} particles is too small to benchmark (>= 100)")
    if threads < 1:
        raise ValueError(f"threads = {threads} must be >= 1")
    if repeats < 1:
        raise ValueError(f"repeats = {repeats} must be >= 1")
    state, info, warm, one_step = _warmed_up(n, threads, radius, seed)
    k = _gravity_interval(state, warm["dt"])
    if steps is None:
        # whole multiples of the gravity interval, so that gravity is amortised as in a run
        steps = k * max(2, int(np.ceil(target_seconds / max(one_step, 1e-6) / k)))
    sph.clear_phase_seconds()
    walls, sim_rates, steals = [], [], []
    for _ in range(repeats):
        t_sim0 = state.t
        steal0 = host_steal_seconds()
        t0 = time.perf_counter()
        result = sph.advance(state, steps)
        walls.append(time.perf_counter() - t0)
        steal1 = host_steal_seconds()
        sim_rates.append((state.t - t_sim0) / walls[-1])
        steals.append(None if steal0 is None or steal1 is None else (steal1 - steal0) / walls[-1])
    order = np.argsort(walls)
    wall = float(walls[order[len(order) // 2]])             # the median repetition
    sim_rate = float(sim_rates[order[len(order) // 2]])
    phases = {k: v / (steps * repeats) for k, v in sph.phase_seconds().items()}
    rate = state.n * steps / wall
    rates = [state.n * steps / w for w in walls]
    given = [_rate_on_cpus_given(r, threads, st) for r, st in zip(rates, steals)]
    # the peak of the run-like part only: the diagnostics below (a second tree with its own
    # output arrays) would add ~0.1 kB per particle that no run allocates
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    # the Python work of pyexp.simulation.run between two chunks
    t0 = time.perf_counter()
    _first_non_finite(state)
    _conserved_row(state, result)
    python_per_chunk = time.perf_counter() - t0
    chunk_steps = OutputConfig().chunk_steps
    _, _, tree = gravity.tree(state.x, state.m, state.h, state.numerics.gravity_theta,
                              state.numerics.gravity_leaf_size)
    interactions = tree["particle_particle"] + tree["particle_node"]
    return {
        "n": state.n,
        "n_requested": n,
        "threads": threads,
        "team_size": sph.thread_report()[1],
        "steps": steps,
        "repeats": repeats,
        "rates": rates,
        "simulated_rates": sim_rates,
        # CPUs the hypervisor took, mean over each repetition (None: not reported here), and
        # each repetition's rate had the host run all threads' CPUs (None: unknown)
        "steal_cpus": steals,
        "rates_on_cpus_given": given,
        "steal_cpus_median": _median_known(steals),
        "particle_steps_per_second_on_cpus_given": _median_known(given),
        "wall_seconds": wall,
        "particle_steps_per_second": rate,
        "particle_steps_per_second_per_core": rate / threads,
        "seconds_per_step": wall / steps,
        "ns_per_particle_step": 1e9 * wall / (state.n * steps) * threads,
        "dt": result["dt"],
        "simulated_seconds_per_wall_second": sim_rate,
        "phases": phases,
        "python_seconds_per_chunk": python_per_chunk,
        "python_seconds_per_step": python_per_chunk / chunk_steps,
        "chunk_steps": chunk_steps,
        "neighbour_rebuilds": result["rebuilds"],
        "mean_neighbours": result["pairs"] / state.n,
        "bonet_lok_fallbacks": info["bonet_lok_fallbacks"],
        "gravity_evaluations": result["gravity_evaluations"],
        "steps_per_gravity_evaluation": steps / max(result["gravity_evaluations"], 1),
        "gravity_tree": {"build_seconds": tree["build_seconds"], "walk_seconds": tree["walk_seconds"],
                         "interactions": interactions,
                         "interactions_per_second": interactions / max(tree["walk_seconds"], 1e-12),
                         "nodes": tree["nodes"]},
        "peak_rss_bytes": peak_rss,
        "bytes_per_particle": peak_rss / state.n,
        # the reference run's wall time at this rate and step, meaningful for N near 1e5
        "reference_run_projected_hours": REFERENCE_SIMULATED_SECONDS / sim_rate / 3600.0,
        "physics": PHYSICS,
    }


def _median_known(values):
    """The upper-middle of the values that are not None (None if there are none)."""
    known = sorted(v for v in values if v is not None)
    return float(known[len(known) // 2]) if known else None


def _child_python(*args: str) -> list[str]:
    """The command line of a child Python that imports the same pyexp as this process: this
    interpreter with ``-P`` (no working folder on ``sys.path``)."""
    return [sys.executable, "-P", *args]


def benchmark_in_subprocess(n: int, threads: int, repeats: int = 3) -> dict:
    """``benchmark(n, threads)`` in a fresh Python process (its own peak RSS).

    The child is started with ``-P`` (Python >= 3.11: the working folder is not put on
    ``sys.path``), so that the package it imports is the one this process runs, never a source
    folder ``pyexp/`` in the working folder (the repository root, where the source tree has no
    compiled kernels)."""
    code = ("import json, sys; from pyexp import bench, memory; "
            "memory.return_freed_memory_to_os(); "
            f"print(json.dumps(bench.benchmark({int(n)}, {int(threads)}, repeats={int(repeats)})))")
    out = subprocess.run(_child_python("-c", code), capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"benchmark n = {n}, threads = {threads} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


#: what the other build's child prints: its rate, and which code it is (a build from before
#: pyexp.provenance names its version and folder only)
_AB_CHILD = (
    "import json, sys; from pyexp import bench, memory\n"
    "try:\n    from pyexp.provenance import code_info, revision_label\n"
    "    code = revision_label(code_info())\n"
    "except ImportError:\n    import pyexp; code = f'pyexp {{pyexp.__version__}} at {{pyexp.__path__[0]}}'\n"
    "memory.return_freed_memory_to_os()\n"
    "r = bench.benchmark({n}, {threads}, repeats={repeats}, target_seconds={target})\n"
    "print(json.dumps({{'code': code, 'rate': r['particle_steps_per_second'],\n"
    "                  'sim_rate': r['simulated_seconds_per_wall_second'], 'dt': r['dt']}}))\n")


def _one_build(python: str, n: int, threads: int, repeats: int, target_seconds: float) -> dict:
    code = _AB_CHILD.format(n=int(n), threads=int(threads), repeats=int(repeats),
                            target=float(target_seconds))
    out = subprocess.run([python, "-P", "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"the benchmark of {python} (n = {n}, threads = {threads}) failed:\n"
                           f"{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def ab_compare(other_python: str, n: int = REFERENCE_PARTICLES, threads: int = 2, pairs: int = 6,
               repeats: int = 1, target_seconds: float = 4.0, echo=print) -> dict:
    """This build (A) against another installed build (B: the Python of its environment, e.g.
    a venv made by ``benchmarks/install_build.sh COMMIT``), on the same benchmark point, in
    ``pairs`` pairs of fresh processes alternating A B, B A, A B, ... (so that a drift of the
    host's speed, 1.3x within a minute here, falls on both alike). Each pair gives the ratio
    of A's to B's particle-steps per second and of their simulated seconds per wall-clock
    second (time to solution counts the step size too); reported: the median ratio and its
    spread (min-max over the pairs), with every rate."""
    if pairs < 1:
        raise ValueError(f"pairs = {pairs} must be >= 1")
    builds = {"A": sys.executable, "B": str(other_python)}
    rows = []
    for k in range(pairs):
        order = ("A", "B") if k % 2 == 0 else ("B", "A")
        got = {who: _one_build(builds[who], n, threads, repeats, target_seconds) for who in order}
        row = {"order": "".join(order), "rate_a": got["A"]["rate"], "rate_b": got["B"]["rate"],
               "sim_rate_a": got["A"]["sim_rate"], "sim_rate_b": got["B"]["sim_rate"],
               "dt_a": got["A"]["dt"], "dt_b": got["B"]["dt"],
               "code_a": got["A"]["code"], "code_b": got["B"]["code"]}
        row["ratio"] = row["rate_a"] / row["rate_b"]
        row["sim_ratio"] = row["sim_rate_a"] / row["sim_rate_b"]
        rows.append(row)
        if echo:
            echo(f"  pair {k + 1} ({row['order']}): A {row['rate_a']:.3g}, B {row['rate_b']:.3g} "
                 f"particle-steps/s: A/B = {row['ratio']:.3f} (simulated s per wall s: "
                 f"{row['sim_ratio']:.3f})")
    ratios = sorted(r["ratio"] for r in rows)
    sim_ratios = sorted(r["sim_ratio"] for r in rows)
    return {"n": n, "threads": threads, "pairs": pairs, "repeats": repeats,
            "python_a": builds["A"], "python_b": builds["B"],
            "code_a": rows[0]["code_a"], "code_b": rows[0]["code_b"],
            "ratio_median": float(np.median(ratios)), "ratio_min": ratios[0],
            "ratio_max": ratios[-1], "sim_ratio_median": float(np.median(sim_ratios)),
            "sim_ratio_min": sim_ratios[0], "sim_ratio_max": sim_ratios[-1], "rows": rows}


def pooled(rounds_of_a_point: list[dict]) -> dict:
    """One point's figures from several rounds (fresh processes at different minutes).

    All timed repetitions of all rounds are pooled: ``particle_steps_per_second`` and
    ``simulated_seconds_per_wall_second`` are their medians (the upper middle one, an actual
    timing, as ``benchmark`` takes it) and ``best_...`` their maxima (the machine's cores are
    shared, and contention only ever slows a run down, so the best is the code on an idle
    machine and the median what a run meets); the hypervisor's steal and the rates on the CPUs
    the host gave are pooled and their medians taken the same way (repetitions where they are
    unknown left out); ``peak_rss_bytes`` is the largest of the rounds;
    the per-phase seconds and the other figures are those of the round whose own rate is the
    median round's. A single round is returned as it is, with its best added."""
    if not rounds_of_a_point:
        raise ValueError("pooled() needs at least one round")
    ordered = sorted(rounds_of_a_point, key=lambda r: r["particle_steps_per_second"])
    row = dict(ordered[len(ordered) // 2])
    rates = [x for r in rounds_of_a_point for x in r["rates"]]
    sim_rates = [x for r in rounds_of_a_point for x in r["simulated_rates"]]
    row["rounds"] = len(rounds_of_a_point)
    row["best_particle_steps_per_second"] = float(max(rates))
    row["best_simulated_seconds_per_wall_second"] = float(max(sim_rates))
    if len(rounds_of_a_point) == 1:
        return row
    median = float(sorted(rates)[len(rates) // 2])
    sim_median = float(sorted(sim_rates)[len(sim_rates) // 2])
    row["rates"] = rates
    row["simulated_rates"] = sim_rates
    row["steal_cpus"] = [x for r in rounds_of_a_point for x in r.get("steal_cpus", [])]
    row["rates_on_cpus_given"] = [x for r in rounds_of_a_point
                                  for x in r.get("rates_on_cpus_given", [])]
    row["steal_cpus_median"] = _median_known(row["steal_cpus"])
    row["particle_steps_per_second_on_cpus_given"] = _median_known(row["rates_on_cpus_given"])
    row["particle_steps_per_second"] = median
    row["particle_steps_per_second_per_core"] = median / row["threads"]
    row["seconds_per_step"] = row["n"] / median
    row["wall_seconds"] = row["steps"] * row["n"] / median
    row["ns_per_particle_step"] = 1e9 / median * row["threads"]
    row["simulated_seconds_per_wall_second"] = sim_median
    row["reference_run_projected_hours"] = REFERENCE_SIMULATED_SECONDS / sim_median / 3600.0
    row["peak_rss_bytes"] = max(r["peak_rss_bytes"] for r in rounds_of_a_point)
    row["bytes_per_particle"] = row["peak_rss_bytes"] / row["n"]
    return row


def paired_efficiency(n: int = REFERENCE_PARTICLES, threads: tuple = (1, 2), pairs: int = 4,
                      target_seconds: float = 10.0, radius: float = 50e3, seed: int = 0,
                      echo=None) -> dict:
    """Parallel efficiency from ``threads[0]`` to ``threads[1]`` measured in pairs of blocks in
    one process, in the order A B B A, then B A A B, and so on (a drift of the machine's speed
    within a pair cancels to first order): every block is the same number of steps, a whole
    gravity interval k at the start (sized so that a block at the larger thread count takes
    about ``target_seconds``; one at the smaller takes proportionally longer), of the same run,
    so both thread counts do nearly the same work on the same particles within a minute or two
    of each other. Separate processes at different minutes cannot do that on a shared host
    whose one-thread speed moved by 1.2x between blocks of one pair with no steal at all
    (docs/performance.md). Each block records its tree evaluations and the threads that ran
    (the interval adapts as the run goes, so a pair whose blocks differ in tree evaluations is
    flagged in ``pair_equal_work``). Per pair: the wall-clock efficiency (mean rate of the
    blocks at the larger count over that at the smaller, per thread) and the same on the CPUs
    the host gave (steal removed, see ``_rate_on_cpus_given``); the result has their medians
    (upper middle), their means, and every block."""
    few, many = (int(t) for t in threads)
    if n < 100:
        raise ValueError(f"n = {n} particles is too small to benchmark (>= 100)")
    if not 1 <= few < many:
        raise ValueError(f"threads = {threads} must be two counts, 1 <= the first < the second")
    if pairs < 1:
        raise ValueError(f"pairs = {pairs} must be >= 1")
    state, _, warm, one_step = _warmed_up(n, many, radius, seed)
    k = _gravity_interval(state, warm["dt"])
    steps = k * max(1, int(np.ceil(target_seconds / max(one_step, 1e-6) / k)))

    def block(t):
        sph.set_threads(t)
        steal0 = host_steal_seconds()
        t0 = time.perf_counter()
        result = sph.advance(state, steps)
        wall = time.perf_counter() - t0
        steal1 = host_steal_seconds()
        steal = None if steal0 is None or steal1 is None else (steal1 - steal0) / wall
        rate = state.n * result["steps"] / wall
        return {"threads": t, "team_size": sph.thread_report()[1], "steps": result["steps"],
                "gravity_evaluations": result["gravity_evaluations"], "wall_seconds": wall,
                "rate": rate, "steal_cpus": steal,
                "rate_on_cpus_given": _rate_on_cpus_given(rate, t, steal)}

    blocks, wall_eff, given_eff, equal_work = [], [], [], []
    for p in range(pairs):
        order = (few, many, many, few) if p % 2 == 0 else (many, few, few, many)
        these = [block(t) for t in order]
        blocks.append(these)

        def mean(key, t):
            values = [b[key] for b in these if b["threads"] == t]
            return None if any(v is None for v in values) else sum(values) / len(values)

        wall_eff.append(mean("rate", many) / mean("rate", few) / (many / few))
        a, b = mean("rate_on_cpus_given", few), mean("rate_on_cpus_given", many)
        given_eff.append(None if a is None or b is None else b / a / (many / few))
        equal_work.append(len({x["gravity_evaluations"] for x in these}) == 1)
        if echo is not None:
            echo(f"  pair {p + 1}/{pairs}: " + ", ".join(
                f"{x['threads']} thr {x['rate']:.3e}" + (f" (steal {x['steal_cpus']:.2f})"
                                                         if x["steal_cpus"] is not None else "")
                for x in these) + f" -> {100 * wall_eff[-1]:.0f} %"
                + (f", {100 * given_eff[-1]:.0f} % on the CPUs given"
                   if given_eff[-1] is not None else "")
                + ("" if equal_work[-1] else " (blocks differ in tree evaluations)"))
    return {"n": state.n, "threads": [few, many], "pairs": pairs, "steps_per_block": steps,
            "efficiency": _median_known(wall_eff),
            "efficiency_on_cpus_given": _median_known(given_eff),
            "efficiency_mean": sum(wall_eff) / len(wall_eff),
            "pair_efficiencies": wall_eff, "pair_efficiencies_on_cpus_given": given_eff,
            "pair_equal_work": equal_work,
            "blocks": blocks, "physics": PHYSICS}


def parallel_efficiency_on_cpus_given(few: dict, many: dict) -> float | None:
    """Speed-up per thread from point ``few`` to ``many`` (rows of ``benchmark`` or ``pooled``)
    with each rate taken on the CPUs the host gave, i.e. with the hypervisor's steal removed;
    None where the steal is not reported."""
    a = few.get("particle_steps_per_second_on_cpus_given")
    b = many.get("particle_steps_per_second_on_cpus_given")
    if a is None or b is None:
        return None
    return (b / a) / (many["threads"] / few["threads"])


def main_table(ns=(20_000, 100_000), threads=(1, 2), as_json=False, echo=print,
               fresh_process: bool = True, repeats: int = 3, rounds: int = 1) -> list[dict]:
    """Runs every (n, threads) pair and prints a table (or one JSON object per line), then the
    parallel efficiency and the growth of the cost per particle-step with N.

    With ``rounds`` > 1 every point is measured that many times, the points interleaved (all
    points once, then all again), so that points compared with each other (1 and 2 threads,
    small and large N) saw the same minutes of this shared machine; see ``pooled``."""
    if rounds < 1:
        raise ValueError(f"rounds = {rounds} must be >= 1")
    names = ("neighbours", "sph_setup", "sph_pairs", "damage", "plasticity", "integration",
             "gravity")
    short = ("neigh", "setup", "pairs", "damage", "plast", "integ", "grav")
    points = [(n, t) for n in ns for t in threads]
    measured = {point: [] for point in points}
    for round_ in range(rounds):
        for n, t in points:
            measured[(n, t)].append(benchmark_in_subprocess(n, t, repeats) if fresh_process
                                    else benchmark(n, t, repeats=repeats))
            if rounds > 1 and not as_json:
                echo(f"  round {round_ + 1}/{rounds}: N = {n}, {t} thread(s): "
                     f"{measured[(n, t)][-1]['particle_steps_per_second']:.3e} particle-steps/s")
    rows = [pooled(measured[point]) for point in points]
    if not as_json:
        echo("seconds per step by phase (gravity amortised over k steps); python: per step between "
             f"chunks of {OutputConfig().chunk_steps}; steal: CPUs the hypervisor took meanwhile"
             + (f"; median of {rounds} interleaved rounds x {repeats} repetitions, best in "
                "brackets" if rounds > 1 else ""))
        echo(f"{'N':>8} {'thr':>3} {'p-steps/s':>10} {'/core':>9} {'sim s/s':>7} {'dt s':>6} "
             f"{'nbrs':>5} " + " ".join(f"{h:>7}" for h in short) + f" {'python':>7} {'k':>4} "
             f"{'B/part':>7} {'ref h':>6} {'steal':>5}" + (f" {'(best p-steps/s, sim s/s)':>26}" if rounds > 1 else ""))
    for r in rows:
        if as_json:
            echo(json.dumps(r))
        else:
            p = r["phases"]
            echo(f"{r['n']:>8} {r['threads']:>3} {r['particle_steps_per_second']:>10.3e} "
                 f"{r['particle_steps_per_second_per_core']:>9.2e} "
                 f"{r['simulated_seconds_per_wall_second']:>7.3f} {r['dt']:>6.3f} "
                 f"{r['mean_neighbours']:>5.1f} " + " ".join(f"{p[k]:>7.4f}" for k in names)
                 + f" {r['python_seconds_per_step']:>7.5f} {r['steps_per_gravity_evaluation']:>4.0f} "
                 f"{r['bytes_per_particle']:>7.0f} {r['reference_run_projected_hours']:>6.1f} "
                 + (f"{r['steal_cpus_median']:>5.2f}" if r.get("steal_cpus_median") is not None
                    else f"{'-':>5}")
                 + (f" ({r['best_particle_steps_per_second']:.3e}, "
                    f"{r['best_simulated_seconds_per_wall_second']:.3f})" if rounds > 1 else ""))
    if not as_json:
        if len(threads) > 1:
            for n in ns:
                by_t = {r["threads"]: r for r in rows if r["n_requested"] == n}
                t1, tmax = min(by_t), max(by_t)
                eff = (by_t[tmax]["particle_steps_per_second"]
                       / by_t[t1]["particle_steps_per_second"]) / (tmax / t1)
                best = (by_t[tmax]["best_particle_steps_per_second"]
                        / by_t[t1]["best_particle_steps_per_second"]) / (tmax / t1)
                echo(f"parallel efficiency at N = {n}: {100 * eff:.0f} % ({t1} -> {tmax} threads)"
                     + (f"; {100 * best:.0f} % between the best timings" if rounds > 1 else ""))
                given = parallel_efficiency_on_cpus_given(by_t[t1], by_t[tmax])
                if given is not None:
                    echo(f"  on the CPU time the host gave: {100 * given:.0f} % (hypervisor steal, "
                         f"median: {by_t[t1]['steal_cpus_median']:.2f} CPUs at {t1} thread(s), "
                         f"{by_t[tmax]['steal_cpus_median']:.2f} at {tmax})")
        if len(ns) > 1:
            for t in threads:
                by_n = {r["n_requested"]: r for r in rows if r["threads"] == t}
                n0, n1 = min(by_n), max(by_n)
                growth = by_n[n1]["ns_per_particle_step"] / by_n[n0]["ns_per_particle_step"] - 1
                echo(f"cost per particle-step from N = {n0} to {n1} on {t} thread(s): "
                     f"{100 * growth:+.0f} %")
    return rows


if __name__ == "__main__":
    main_table()
