"""analysis/atlas/reproduction.py: runs computed again against the lost workspace's table."""

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "analysis" / "atlas" / "reproduction.py"
spec = importlib.util.spec_from_file_location("reproduction", SCRIPT)
reproduction = importlib.util.module_from_spec(spec)
spec.loader.exec_module(reproduction)


def _before(rid, steps, m, b, c, cls, wall, status="done"):
    return {"run_id": rid, "status": status, "steps": str(steps), "m_lr_ratio": m, "b_a": b,
            "c_a": c, "shape_class": cls, "wall_seconds": str(wall)}


def _now(rid, steps, m, b, c, cls, wall, status="done"):
    return {"run_id": rid, "status": status, "v_imp": 50.0, "theta_imp": 5.0, "n_particles": 2000,
            "steps": steps, "m_lr_ratio": m, "b_a": b, "c_a": c, "shape_class": cls,
            "wall_seconds": wall}


def test_only_runs_finished_in_both_are_compared_and_the_changes_are_signed():
    before = [_before("a", 100, "2.0", "0.5", "0.4", "bilobed", 100.0),
              _before("b", 200, "0.15", "", "", "super-catastrophic", 50.0),
              _before("c", 300, "1.0", "0.9", "0.8", "spherical", 10.0),
              _before("d", 300, "1.0", "0.9", "0.8", "spherical", 10.0, status="running")]
    now = [_now("a", 101, 2.0, 0.52, 0.4, "bilobed", 150.0),
           _now("b", 200, 0.15, None, None, "super-catastrophic", 60.0),
           _now("c", 300, 1.0, 0.9, 0.8, "spherical", 10.0, status="running"),
           _now("d", 300, 1.0, 0.9, 0.8, "spherical", 10.0),
           _now("e", 300, 1.0, 0.9, 0.8, "spherical", 10.0)]
    rows = reproduction.compare(before, now)
    assert [r["run_id"] for r in rows] == ["a", "b"]
    assert abs(rows[0]["b_a_change"] - 0.02) < 1e-15 and rows[0]["m_lr_ratio_change"] == 0.0
    assert rows[1]["b_a_change"] == 0.0                     # no axes in either: no change
    text = reproduction.summary(rows, n_before=3)
    assert text.startswith("2 of the 3 finished runs of the lost workspace computed again: "
                           "the same number of steps in 1, the same class in 2")
    assert "b_a: largest change 2.00e-02 (50 m/s, 5 deg, N = 2000)" in text
    assert "median 1.35 (1.20-1.50)" in text
    assert reproduction.summary([], 3).startswith("none of the 3")
    same = reproduction.compare(before[:1], [_now("a", 100, 2.0, 0.5, 0.4, "bilobed", 100.0)])
    assert "b_a: no change in any run" in reproduction.summary(same, 1)


def test_the_command_names_a_missing_input_and_a_missing_column(tmp_path, capsys):
    ws = tmp_path / "ws"
    ws.mkdir()
    assert reproduction.main(["--workspace", str(ws), "--before", str(tmp_path / "b.csv"),
                              "--csv", str(tmp_path / "r.csv")]) == 2
    assert f"no catalogue {ws / 'catalog.sqlite'}" in capsys.readouterr().err
    from pyexp.catalogue import Catalogue

    Catalogue(ws / "catalog.sqlite").close()
    (tmp_path / "b.csv").write_text("run_id,status\nx,done\n")
    assert reproduction.main(["--workspace", str(ws), "--before", str(tmp_path / "b.csv"),
                              "--csv", str(tmp_path / "r.csv")]) == 0
    assert "none of the 1 finished runs" in capsys.readouterr().out
    assert reproduction.main(["--workspace", str(ws), "--before", str(tmp_path),
                              "--csv", str(tmp_path / "r.csv")]) == 2
    assert "no table of the lost workspace" in capsys.readouterr().err
