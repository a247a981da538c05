import sys
"""The benchmark's figures are consistent with each other (never a speed assertion)."""

import pytest

from pyexp import bench, cli


@pytest.fixture(scope="module")
def row():
    return bench.benchmark(3000, 1, target_seconds=0.3)


def test_phases_account_for_the_step(row):
    # every phase of the step is timed: their sum is the wall time per step up to the Python
    # call overhead of one advance() (and gravity amortised exactly over whole intervals)
    p = row["phases"]
    timed = sum(p[k] for k in bench.sph.PHASES)
    mean_step = sum(row["n"] / r for r in row["rates"]) / row["repeats"]     # s per step
    assert 0.8 * mean_step < timed <= 1.02 * mean_step
    assert p["derivatives"] == pytest.approx(p["sph_setup"] + p["sph_pairs"] + p["damage"])
    assert p["gravity"] == pytest.approx(p["gravity_build"] + p["gravity_walk"])
    assert p["sph_pairs"] > p["sph_setup"]       # the pair pass is the bulk of the SPH work


def test_rates_and_memory_are_consistent(row):
    assert row["particle_steps_per_second"] == pytest.approx(
        row["n"] * row["steps"] / row["wall_seconds"])
    assert row["particle_steps_per_second"] == pytest.approx(sorted(row["rates"])[1])   # median
    assert row["simulated_seconds_per_wall_second"] == pytest.approx(
        row["steps"] * row["dt"] / row["wall_seconds"], rel=0.05)   # dt varies a little
    assert row["bytes_per_particle"] == pytest.approx(row["peak_rss_bytes"] / row["n"])
    assert row["reference_run_projected_hours"] == pytest.approx(
        bench.REFERENCE_SIMULATED_SECONDS / row["simulated_seconds_per_wall_second"] / 3600)
    assert row["python_seconds_per_step"] == pytest.approx(
        row["python_seconds_per_chunk"] / row["chunk_steps"])


def test_bad_arguments_are_refused_before_any_compute():
    with pytest.raises(ValueError, match="n = 10"):
        bench.benchmark(10, 1)
    with pytest.raises(ValueError, match="threads = 0"):
        bench.benchmark(1000, 0)
    with pytest.raises(ValueError, match="repeats = 0"):
        bench.benchmark(1000, 1, repeats=0)


def test_freed_memory_goes_back_to_the_os():
    import resource

    import numpy as np

    from pyexp.memory import return_freed_memory_to_os

    def resident():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()

    assert return_freed_memory_to_os()
    # a 4 MB block freed: with the threshold fixed it leaves the resident set again, each time
    for _ in range(3):
        before = resident()
        block = np.ones(512 * 1024)
        assert resident() > before + 3_000_000
        del block
        assert resident() < before + 1_000_000


def _round(rates, threads=2, n=1000, dt=0.5, rss=4_000_000, tag=0):
    rate = sorted(rates)[len(rates) // 2]
    return {"n": n, "threads": threads, "steps": 10, "dt": dt, "rates": list(rates),
            "simulated_rates": [r / n * dt for r in rates],
            "particle_steps_per_second": rate, "peak_rss_bytes": rss, "tag": tag}


def test_rounds_are_pooled_median_and_best():
    # own medians 2e5, 4e5, 7e5: the median round (B) is not where the pooled median (5e5),
    # the best (9e5, in A) or the largest peak (in C) are
    rounds = [_round([1.0e5, 2.0e5, 9.0e5], tag=1), _round([3.0e5, 4.0e5, 5.0e5], tag=2),
              _round([6.0e5, 7.0e5, 8.0e5], tag=3, rss=5_000_000)]
    row = bench.pooled(rounds)
    assert row["rounds"] == 3 and len(row["rates"]) == 9
    assert row["particle_steps_per_second"] == pytest.approx(5.0e5)     # median of the nine
    assert row["best_particle_steps_per_second"] == pytest.approx(9.0e5)
    assert row["particle_steps_per_second_per_core"] == pytest.approx(2.5e5)
    assert row["simulated_seconds_per_wall_second"] == pytest.approx(5.0e5 / 1000 * 0.5)
    assert row["best_simulated_seconds_per_wall_second"] == pytest.approx(9.0e5 / 1000 * 0.5)
    assert row["reference_run_projected_hours"] == pytest.approx(
        bench.REFERENCE_SIMULATED_SECONDS / 250.0 / 3600)
    assert row["seconds_per_step"] == pytest.approx(1000 / 5.0e5)
    assert row["tag"] == 2                       # phases etc. from the median round
    assert row["bytes_per_particle"] == pytest.approx(5_000_000 / 1000)   # the largest peak
    # an even count: the upper middle timing, as benchmark() takes it
    assert bench.pooled(rounds[:2])["particle_steps_per_second"] == pytest.approx(4.0e5)
    with pytest.raises(ValueError, match="at least one round"):
        bench.pooled([])


def test_a_single_round_is_returned_as_measured():
    one = _round([3.0e5, 1.0e5, 2.0e5], tag=7)
    one["simulated_seconds_per_wall_second"] = 123.0      # as benchmark() measured it
    row = bench.pooled([one])
    assert row["simulated_seconds_per_wall_second"] == 123.0
    assert row["particle_steps_per_second"] == pytest.approx(2.0e5)
    assert row["best_particle_steps_per_second"] == pytest.approx(3.0e5)


def test_zero_rounds_refused_before_any_compute(monkeypatch):
    def no_compute(*args, **kwargs):
        raise AssertionError("a benchmark ran before the arguments were checked")

    monkeypatch.setattr(bench, "benchmark_in_subprocess", no_compute)
    monkeypatch.setattr(bench, "benchmark", no_compute)
    with pytest.raises(ValueError, match="rounds = 0"):
        bench.main_table(ns=(20_000,), threads=(1,), rounds=0, echo=lambda *_: None)


def test_host_steal_is_read_from_the_kernels_cpu_line(tmp_path, monkeypatch):
    import os

    stat = tmp_path / "stat"
    # user nice system idle iowait irq softirq steal guest guest_nice
    stat.write_text("cpu  100 0 50 1000 0 0 0 250 0 0\ncpu0 50 0 25 500 0 0 0 125 0 0\n")
    monkeypatch.setattr(bench, "_PROC_STAT", str(stat))
    assert bench.host_steal_seconds() == pytest.approx(250 / os.sysconf("SC_CLK_TCK"))
    stat.write_text("intr 12 3\n")
    assert bench.host_steal_seconds() is None
    monkeypatch.setattr(bench, "_PROC_STAT", str(tmp_path / "absent"))
    assert bench.host_steal_seconds() is None


def test_rates_on_the_cpus_the_host_gave():
    # two threads at 4.5e5 while the host took half a CPU: 6e5 had it run both
    assert bench._rate_on_cpus_given(4.5e5, 2, 0.5) == pytest.approx(6.0e5)
    assert bench._rate_on_cpus_given(3.0e5, 1, 0.0) == pytest.approx(3.0e5)
    assert bench._rate_on_cpus_given(3.0e5, 1, None) is None
    assert bench._rate_on_cpus_given(3.0e5, 1, 1.0) is None       # nothing of ours ran
    few = {"threads": 1, "particle_steps_per_second_on_cpus_given": 3.0e5}
    many = {"threads": 2, "particle_steps_per_second_on_cpus_given": 5.4e5}
    assert bench.parallel_efficiency_on_cpus_given(few, many) == pytest.approx(0.9)
    assert bench.parallel_efficiency_on_cpus_given(few, {"threads": 2}) is None


def test_benchmark_records_the_steal_of_every_repetition(row):
    assert len(row["steal_cpus"]) == row["repeats"]
    if bench.host_steal_seconds() is None:
        # a kernel without /proc/stat's steal: every figure that needs it is unknown, not 0
        assert row["steal_cpus"] == [None] * row["repeats"]
        assert row["rates_on_cpus_given"] == [None] * row["repeats"]
        assert row["steal_cpus_median"] is None
        return
    for rate, steal, given in zip(row["rates"], row["steal_cpus"], row["rates_on_cpus_given"]):
        assert 0.0 <= steal
        if steal < row["threads"]:
            assert given == pytest.approx(rate * row["threads"] / (row["threads"] - steal))
        else:
            assert given is None
    steals = sorted(row["steal_cpus"])
    assert row["steal_cpus_median"] == pytest.approx(steals[len(steals) // 2])


def test_rounds_pool_the_steal_and_the_rates_on_the_cpus_given():
    rounds = [_round([1.0e5, 2.0e5, 3.0e5]), _round([4.0e5, 5.0e5, 6.0e5])]
    rounds[0].update(steal_cpus=[0.5, 0.0, None], rates_on_cpus_given=[1.33e5, 2.0e5, None])
    rounds[1].update(steal_cpus=[0.2, 0.1, 0.0], rates_on_cpus_given=[4.4e5, 5.3e5, 6.0e5])
    row = bench.pooled(rounds)
    assert row["steal_cpus"] == [0.5, 0.0, None, 0.2, 0.1, 0.0]
    assert row["steal_cpus_median"] == pytest.approx(0.1)        # of the five known
    assert row["particle_steps_per_second_on_cpus_given"] == pytest.approx(4.4e5)


def test_paired_efficiency_is_the_ratio_of_its_own_blocks():
    r = bench.paired_efficiency(3000, (1, 2), pairs=2, target_seconds=0.2)
    assert [[b["threads"] for b in pair] for pair in r["blocks"]] == [[1, 2, 2, 1], [2, 1, 1, 2]]
    for pair, eff, given, equal in zip(r["blocks"], r["pair_efficiencies"],
                                       r["pair_efficiencies_on_cpus_given"], r["pair_equal_work"]):
        one = [b["rate"] for b in pair if b["threads"] == 1]
        two = [b["rate"] for b in pair if b["threads"] == 2]
        assert eff == pytest.approx(sum(two) / sum(one) / 2)
        # the same work in every block: the steps asked for, the threads asked for, and (the
        # block being a whole gravity interval k) one tree evaluation each, the flag agreeing
        assert [b["steps"] for b in pair] == [r["steps_per_block"]] * 4
        assert [b["team_size"] for b in pair] == [b["threads"] for b in pair]
        assert equal == (len({b["gravity_evaluations"] for b in pair}) == 1)
        assert all(b["gravity_evaluations"] >= 1 for b in pair)
        if given is not None:
            g1 = [b["rate_on_cpus_given"] for b in pair if b["threads"] == 1]
            g2 = [b["rate_on_cpus_given"] for b in pair if b["threads"] == 2]
            assert given == pytest.approx(sum(g2) / sum(g1) / 2)
    assert r["efficiency"] == pytest.approx(max(r["pair_efficiencies"]))   # upper middle of 2
    assert r["efficiency_mean"] == pytest.approx(sum(r["pair_efficiencies"]) / 2)


def test_paired_efficiency_refuses_bad_arguments_before_any_compute(monkeypatch):
    def no_compute(*args, **kwargs):
        raise AssertionError("bodies were built before the arguments were checked")

    monkeypatch.setattr(bench, "_colliding_spheres", no_compute)
    with pytest.raises(ValueError, match=r"threads = \(2, 2\)"):
        bench.paired_efficiency(3000, (2, 2))
    with pytest.raises(ValueError, match="pairs = 0"):
        bench.paired_efficiency(3000, (1, 2), pairs=0)
    with pytest.raises(ValueError, match="n = 50"):
        bench.paired_efficiency(50, (1, 2))


def test_cli_efficiency_needs_two_thread_counts(capsys):
    from pyexp import cli

    assert cli.main(["bench", "--efficiency", "--threads", "2"]) == 2
    assert "two thread counts" in capsys.readouterr().err
    assert cli.main(["bench", "--efficiency", "--pairs", "0"]) == 2
    assert cli.main(["bench", "--efficiency", "--n", "50"]) == 2
    assert "--n 50 is too small" in capsys.readouterr().err


def test_the_benchmarks_child_python_is_not_shadowed_by_a_source_folder(tmp_path, monkeypatch):
    # `pyexp bench` measures in child Pythons; started from a folder with a `pyexp/` in it (the
    # repository root, whose source tree has no compiled kernels) they must still import the
    # package this process runs
    import subprocess

    fake = tmp_path / "pyexp"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('the shadowing source folder')\n")
    monkeypatch.chdir(tmp_path)
    out = subprocess.run(bench._child_python("-c", "import pyexp.sph; pyexp.sph.kernels(); "
                                             "print(pyexp.__file__)"),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert str(fake) not in out.stdout
    # under the editable install the import hook alone already wins over the folder; -P keeps
    # a regular install safe too (the folder never enters sys.path)
    assert bench._child_python("-c", "x")[:2] == [sys.executable, "-P"]
    probe = subprocess.run(bench._child_python("-c", "import sys; print(repr(sys.path[0]))"),
                           capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() not in ("''", repr(str(tmp_path)))


def test_ab_compare_alternates_the_builds_and_reports_each_pairs_ratio():
    import sys

    r = bench.ab_compare(sys.executable, n=200, threads=1, pairs=3, target_seconds=0.05, echo=None)
    assert [row["order"] for row in r["rows"]] == ["AB", "BA", "AB"]
    for row in r["rows"]:
        assert row["ratio"] == pytest.approx(row["rate_a"] / row["rate_b"], rel=1e-12)
        assert row["sim_ratio"] == pytest.approx(row["sim_rate_a"] / row["sim_rate_b"], rel=1e-12)
        assert row["dt_a"] > 0 and row["dt_b"] > 0
    ratios = sorted(row["ratio"] for row in r["rows"])
    assert (r["ratio_min"], r["ratio_median"], r["ratio_max"]) == (ratios[0], ratios[1], ratios[2])
    assert r["code_a"] == r["code_b"] and r["python_b"] == sys.executable


def test_bench_ab_refuses_a_python_that_is_not_there(capsys):
    assert cli.main(["bench", "--ab", "/nonexistent/venv/bin/python"]) == 2
    assert "no such Python" in capsys.readouterr().err
