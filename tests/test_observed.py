"""Observed shapes: the DAMIT reader and exact polyhedral axes and volumes."""

import math
import os
from pathlib import Path

import numpy as np
import pytest

from pyexp import observed, remnants

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "asteroid-shapes"


def box_mesh(lx, ly, lz):
    v = np.array([[x, y, z] for x in (0, lx) for y in (0, ly) for z in (0, lz)], dtype=float)
    # vertex index = 4 ix + 2 iy + iz; two outward triangles per face
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = []
    for a, b, c, d in quads:
        f += [(a, b, c), (a, c, d)]
    return v, np.array(f)


def icosphere(level):
    t = (1 + 5**0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
         (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    v = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        cache, new = {}, []

        def mid(i, j):
            key = (min(i, j), max(i, j))
            if key not in cache:
                p = v[i] + v[j]
                v.append(p / np.linalg.norm(p))
                cache[key] = len(v) - 1
            return cache[key]

        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = new
    return np.array(v), np.array(f)


def write_damit(path, v, f):
    lines = [f"{len(v)} {len(f)}"] + [f"{float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in v] + \
            [f"{a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def test_box_volume_and_axes_are_exact():
    v, f = box_mesh(4.0, 2.0, 1.0)
    volume, centroid, central = observed.polyhedron_moments(v + 7.0, f)   # anywhere in space
    assert volume == pytest.approx(8.0, rel=1e-14)
    np.testing.assert_allclose(centroid, [9.0, 8.0, 7.5], rtol=1e-14)
    np.testing.assert_allclose(central, np.diag([16, 4, 1]) * 8.0 / 12.0, atol=1e-13)
    # uniform box: second moments L^2 / 12, so the equivalent ellipsoid has full axes L sqrt(5/3)
    np.testing.assert_allclose(observed.inertia_axes(v, f), np.array([4, 2, 1]) * math.sqrt(5 / 3),
                               rtol=1e-13)
    # caliper: the longest dimension of a box is its space diagonal
    assert remnants.caliper_axes(v)[0] == pytest.approx(math.sqrt(21.0), rel=1e-12)


def test_tetrahedron_moments_are_the_known_integrals():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    volume, centroid, central = observed.polyhedron_moments(v, f)
    assert volume == pytest.approx(1 / 6, rel=1e-14)
    np.testing.assert_allclose(centroid, [0.25] * 3, rtol=1e-14)
    # int x^2 dV = 1/60, int x y dV = 1/120 over the unit corner tetrahedron
    expected = np.full((3, 3), 1 / 120 - volume / 16) + np.eye(3) * (1 / 60 - 1 / 120)
    np.testing.assert_allclose(central, expected, atol=1e-15)


def test_fine_ellipsoid_mesh_gives_its_axes_and_volume():
    v, f = icosphere(5)                              # 10242 vertices, 20480 triangles
    v = v * [30.0, 20.0, 10.0]
    res = observed.measure(observed.ShapeModel(v, f))
    assert res["volume_km3"] == pytest.approx(4 / 3 * math.pi * 6000, rel=2e-3)
    assert res["diameter_km"] == pytest.approx(2 * 6000 ** (1 / 3), rel=1e-3)
    inertia = res["inertia"]
    assert (inertia["a_km"], inertia["b_km"], inertia["c_km"]) == pytest.approx((60, 40, 20), rel=2e-3)
    caliper = res["caliper"]
    assert (caliper["a_km"], caliper["b_km"], caliper["c_km"]) == pytest.approx((60, 40, 20), rel=2e-3)
    # the same inertia method on a uniform point cloud filling the ellipsoid (remnants.axes)
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (400_000, 3))
    p = p[np.einsum("ij,ij->i", p, p) <= 1] * [30, 20, 10]
    assert remnants.axes(p, 1.0) == pytest.approx((60, 40, 20), rel=3e-3)


def test_damit_reader_reads_a_written_fixture(tmp_path):
    v, f = box_mesh(3.0, 2.0, 1.0)
    path = tmp_path / "box.txt"
    write_damit(path, v, f)
    model = observed.read_damit(path)
    np.testing.assert_array_equal(model.vertices, v)
    np.testing.assert_array_equal(model.faces, f)
    assert observed.measure(model)["volume_km3"] == pytest.approx(6.0)


@pytest.mark.parametrize("mutate, message", [
    (lambda v, f: (f"{len(v) + 1} {len(f)}", v, f), r"header says 9 vertices"),
    (lambda v, f: (None, v, np.vstack([f[:-1], [[0, 1, 99]]])), r"vertex index 100 outside 1..8"),
    (lambda v, f: (f"{len(v)} {len(f) - 1}", v, f[:-1]), r"open mesh: edge"),
    (lambda v, f: (None, v, np.vstack([f[:-1], f[-1:, ::-1]])), r"same direction"),
    (lambda v, f: ("eight twelve", v, f), r"must be two integers"),
])
def test_bad_damit_files_are_clear_errors(tmp_path, mutate, message):
    v, f = box_mesh(1.0, 1.0, 1.0)
    header, v, f = mutate(v, f)
    path = tmp_path / "bad.txt"
    write_damit(path, v, f)
    if header is not None:
        lines = path.read_text().splitlines()
        lines[0] = header
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(observed.MeshError, match=message):
        observed.read_damit(path)


@pytest.mark.skipif(not (SHARED / "manifest.csv").exists(),
                    reason="the shared asteroid-shapes folder is not on this machine")
def test_the_shared_models_all_read_and_measure():
    rows = observed.read_folder(SHARED)
    assert len(rows) == 43
    for r in rows:
        for method in ("inertia", "caliper"):
            m = r[method]
            assert 0 < m["c_a"] <= m["b_a"] <= 1.0
        assert r["diameter_km"] > 0 or r["scale"].startswith("unscaled")
    itokawa = next(r for r in rows if r["name"] == "itokawa")
    assert itokawa["diameter_km"] == pytest.approx(0.33, rel=0.1)      # ~330 m equivalent sphere
    # published 535 x 294 x 209 m (Fujiwara et al. 2006) are extents along the body axes; the
    # caliper's a is the longest chord, at least that long and not much longer
    assert 0.535 * 0.99 <= itokawa["caliper"]["a_km"] <= 0.535 * 1.1


def test_observed_build_writes_two_rows_per_model(tmp_path, capsys):
    from pyexp import cli

    v, f = box_mesh(4.0, 2.0, 1.0)
    write_damit(tmp_path / "box.txt", v, f)
    ev, ef = icosphere(3)
    write_damit(tmp_path / "ell.txt", ev * [3.0, 2.0, 1.0], ef)
    (tmp_path / "manifest.csv").write_text(
        "number,name,file,original_reference,licence,diameter_km_source,units\n"
        "1,boxy,box.txt,a box,CC0,,km\n"
        "2,elli,ell.txt,an ellipsoid,CC0,10,arbitrary (unscaled)\n")
    out = tmp_path / "shapes.csv"
    assert cli.main(["observed", "build", "--from", str(tmp_path), "--out", str(out)]) == 0
    import csv
    rows = list(csv.DictReader(out.open()))
    assert [(r["name"], r["method"]) for r in rows] == [("boxy", "inertia"), ("boxy", "caliper"),
                                                       ("elli", "inertia"), ("elli", "caliper")]
    assert float(rows[0]["a_km"]) == pytest.approx(4 * math.sqrt(5 / 3), rel=1e-5)
    assert float(rows[2]["diameter_km"]) == pytest.approx(10.0, rel=1e-5)   # scaled to the source D
    assert float(rows[2]["b_a"]) == pytest.approx(2 / 3, rel=0.02)
    assert cli.main(["observed", "build", "--from", str(tmp_path / "nowhere"), "--out", str(out)]) == 2
    assert "no manifest.csv" in capsys.readouterr().err


@pytest.mark.skipif(not (SHARED / "manifest.csv").exists(),
                    reason="the shared asteroid-shapes folder is not on this machine")
def test_the_shipped_table_is_what_the_code_derives_from_the_shared_models(tmp_path):
    shipped = Path(__file__).resolve().parents[1] / "catalog" / "observed_shapes.csv"
    observed.build_table(SHARED, tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == shipped.read_text()


@pytest.mark.skipif(not (SHARED / "lcdb" / "lcdb_fd_basic_2020Mar25.csv").exists(),
                    reason="the shared LCDB table is not on this machine")
def test_observed_stats_finds_the_lcdb_from_another_folder(tmp_path, monkeypatch, capsys):
    # before: the default was taken from the working folder only, so the same command from
    # another folder left the lightcurves out (and the models sized by the LCDB)
    from pyexp import cli

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    assert cli.main(["observed", "stats"]) == 0
    here = capsys.readouterr()
    monkeypatch.chdir(tmp_path)
    assert cli.main(["observed", "stats"]) == 0
    there = capsys.readouterr()
    assert "lightcurves (LCDB)" in here.out and there.out == here.out
    assert "no LCDB table" not in there.err
    assert observed.beside_project(observed.DEFAULT_LCDB) == (SHARED / "lcdb" / "lcdb_fd_basic_2020Mar25.csv")
