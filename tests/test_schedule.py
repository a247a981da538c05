"""The run's chunk schedule (pyexp.schedule) and its run directory (pyexp.rundir)."""

import pytest

from pyexp import schedule
from pyexp.rundir import RunBusy, RunDirectory
from pyexp.schedule import Schedule, at, check_times, reached


def test_reached_and_at_use_one_relative_tolerance():
    t = 1.0e5
    assert reached(t, t) and reached(t * (1 + 0.5 * schedule.TIME_TOLERANCE), t)
    assert not reached(t * (1 + 2 * schedule.TIME_TOLERANCE), t)
    assert at(1e5 * (1 + 5e-13), 1e5) and not at(1e5 * (1 + 5e-12), 1e5)
    assert not at(1e5 + 1e-3, 1e5)
    # below 1 s the tolerance is absolute (1e-12 s): t = 0 is a time like any other
    assert reached(0.0, 0.0) and not reached(1e-9, 0.0)


def test_check_times_stop_short_of_the_end():
    assert check_times(100.0, 50.0, 300.0) == (150.0, 200.0, 250.0)
    # the end itself (within the tolerance) is not a check: it is t_end's own event
    assert check_times(0.0, 0.1, 0.3) == (0.1, 0.2)      # 3 * 0.1 = 0.30000000000000004
    assert check_times(0.0, 10.0, 5.0) == ()


def test_the_next_event_is_the_first_not_reached_and_t_end_comes_last():
    s = Schedule(t_end=100.0, snapshots=(0.0, 50.0, 100.0), outcomes=(100.0,),
                 early_stop_checks=(30.0, 60.0), late_phase_checks=(45.0,), contact=20.0)
    assert s.events == (0.0, 20.0, 30.0, 45.0, 50.0, 60.0, 100.0)
    assert [s.next_event(t) for t in (0.0, 20.0, 44.0, 60.0, 99.0)] == [20.0, 30.0, 45.0, 100.0, 100.0]
    assert s.next_event(100.0) == 100.0 and s.finished(100.0) and not s.finished(99.9)
    assert s.due(s.snapshots, 50.0) == [0, 1]
    assert s.is_early_stop_check(60.0) and not s.is_early_stop_check(45.0)
    assert s.is_late_phase_check(45.0) and not s.is_late_phase_check(50.0)


def test_snapshots_listed_in_order_without_the_ones_being_written(tmp_path):
    rd = RunDirectory(tmp_path / "abc")
    rd.create()
    for name in ("snap_0002.hdf5", "snap_0000.hdf5", "snap_0001.tmp.hdf5", "snap_0001.xdmf"):
        (rd.snapshot_dir / name).write_text("")
    assert [p.name for p in rd.snapshots()] == ["snap_0000.hdf5", "snap_0002.hdf5"]
    assert rd.snapshot_path(3).name == "snap_0003.hdf5" and rd.run_id == "abc"


def test_the_conserved_log_is_cut_back_to_a_checkpoints_time(tmp_path):
    rd = RunDirectory(tmp_path / "r")
    rd.create()
    rd.start_conserved()
    for t in (1.0, 2.0, 3.0):
        rd.append_conserved((t, 1) + (0.0,) * 13)
    rd.truncate_conserved(2.0)
    rows = rd.conserved_path.read_text().splitlines()
    assert rows[0].startswith("# units: s, 1, s, kg") and rows[1].startswith("t,steps,dt")
    assert [float(r.split(",")[0]) for r in rows[2:]] == [1.0, 2.0]


def test_a_run_directory_is_locked_by_one_process_at_a_time(tmp_path):
    rd = RunDirectory(tmp_path / "r")
    rd.create()
    held = rd.lock()
    try:
        with pytest.raises(RunBusy, match="being computed by another process"):
            RunDirectory(tmp_path / "r").lock()
    finally:
        held.close()
    rd.lock().close()        # free again


def test_events_closer_than_the_tolerance_are_one_stop():
    # a check time that differs from a snapshot time by round-off: the chunk stops once, at the
    # first of the two, and the other counts as reached there (no sliver chunk in between)
    t_snap = 3000.0
    t_check = 3000.0 * (1 + 3e-13)
    s = Schedule(t_end=5000.0, snapshots=(t_snap, 5000.0), early_stop_checks=(t_check,))
    assert s.next_event(1000.0) == t_snap
    assert s.next_event(t_snap) == 5000.0
    assert s.is_early_stop_check(t_snap) and s.due(s.snapshots, t_snap) == [0]
