"""Observed asteroid shapes: DAMIT plain-text shape models, their axes and volumes.

A DAMIT text model is ``nV nF`` on the first line, then nV lines ``x y z`` and nF lines
``i j k`` (1-based vertex indices of triangles, counter-clockwise seen from outside). The axes
of a model are measured with the same two methods as the simulated remnants (pyexp.remnants):

- ``inertia``: the uniform ellipsoid with the same volume-normalised second moments as the
  uniform-density polyhedron (Appendix B of the study), the moments being exact polyhedral
  volume integrals: the solid is the signed sum of the tetrahedra (0, p1, p2, p3) of its
  triangles, each with volume det[p1 p2 p3] / 6 and second moment
  int x x^T dV = V / 20 (p1 p1^T + p2 p2^T + p3 p3^T + s s^T), s = p1 + p2 + p3;
  full axes 2 sqrt(5 lambda) with lambda the eigenvalues of the central second moment / V,
  exactly what ``remnants.axes`` gives for a uniform point cloud filling the same solid;
- ``caliper``: ``remnants.caliper_axes`` of the mesh vertices (Fujiwara et al. 1978).

and the volume-equivalent diameter D = (6 V / pi)^(1/3).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import remnants

__all__ = ["ShapeModel", "read_damit", "polyhedron_moments", "inertia_axes", "measure",
           "read_folder", "MeshError", "beside_project", "build_table", "lightcurve_constraints", "lcdb_diameters",
           "shape_statistics", "shapes_table", "read_shapes_table", "unsized_models", "summary",
           "format_summary"]


class MeshError(ValueError):
    """A shape file that is not a valid closed triangle mesh (the message says why)."""


@dataclass(frozen=True)
class ShapeModel:
    vertices: np.ndarray      # (nV, 3), the file's unit
    faces: np.ndarray         # (nF, 3), 0-based vertex indices
    path: str = ""


def read_damit(path) -> ShapeModel:
    """Reads and checks a DAMIT plain-text shape model."""
    path = Path(path)
    try:
        tokens = path.read_text().split()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read ({exc.strerror})") from exc
    if len(tokens) < 2:
        raise MeshError(f"{path}: empty file, expected 'nV nF' on the first line")
    try:
        n_v, n_f = int(tokens[0]), int(tokens[1])
    except ValueError as exc:
        raise MeshError(f"{path}: first line {tokens[:2]} must be two integers 'nV nF'") from exc
    if n_v < 4 or n_f < 4:
        raise MeshError(f"{path}: nV = {n_v}, nF = {n_f}: a closed mesh needs at least 4 of each")
    expected = 2 + 3 * n_v + 3 * n_f
    if len(tokens) != expected:
        raise MeshError(f"{path}: header says {n_v} vertices and {n_f} triangles ({expected} "
                        f"numbers in all), the file has {len(tokens)} numbers")
    try:
        vertices = np.array(tokens[2:2 + 3 * n_v], dtype=float).reshape(n_v, 3)
        faces = np.array(tokens[2 + 3 * n_v:], dtype=np.int64).reshape(n_f, 3) - 1
    except ValueError as exc:
        raise MeshError(f"{path}: non-numeric vertex or non-integer facet entry ({exc})") from exc
    model = ShapeModel(vertices, faces, str(path))
    check_mesh(model)
    return model


def check_mesh(model: ShapeModel) -> None:
    """Finite vertices, indices in range, non-degenerate triangles, and a closed, consistently
    oriented surface: every directed edge appears exactly once and its reverse exactly once."""
    v, f, where = model.vertices, model.faces, model.path or "mesh"
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{where}: non-finite vertex coordinates")
    bad = (f < 0) | (f >= len(v))
    if bad.any():
        k = int(np.flatnonzero(bad.any(axis=1))[0])
        raise MeshError(f"{where}: triangle {k + 1} has vertex index {int(f[k][bad[k]][0]) + 1} "
                        f"outside 1..{len(v)}")
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])):
        raise MeshError(f"{where}: a triangle repeats a vertex")
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    keys = edges[:, 0] * len(v) + edges[:, 1]
    reverse = edges[:, 1] * len(v) + edges[:, 0]
    unique, counts = np.unique(keys, return_counts=True)
    if np.any(counts > 1):
        raise MeshError(f"{where}: an edge is used twice in the same direction (inconsistent "
                        "orientation or a non-manifold edge)")
    missing = ~np.isin(reverse, unique)
    if missing.any():
        e = edges[np.flatnonzero(missing)[0]]
        raise MeshError(f"{where}: open mesh: edge {int(e[0]) + 1}-{int(e[1]) + 1} borders only one "
                        f"triangle ({int(missing.sum())} such edges)")


def polyhedron_moments(vertices, faces):
    """Exact volume, centroid and central second moment int (x - c)(x - c)^T dV of the solid
    bounded by the closed, outward-oriented triangle mesh."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    origin = v.mean(axis=0)                     # reference point near the solid: less round-off
    p1, p2, p3 = (v[f[:, k]] - origin for k in range(3))
    det = np.einsum("ij,ij->i", p1, np.cross(p2, p3))
    vol = det / 6.0
    volume = float(vol.sum())
    if not volume > 0:
        raise MeshError(f"mesh volume {volume} is not positive: triangles must face outward")
    s = p1 + p2 + p3
    first = (vol[:, None] * s / 4.0).sum(axis=0)
    second = np.einsum("i,ij,ik->jk", vol / 20.0, p1, p1) + np.einsum("i,ij,ik->jk", vol / 20.0, p2, p2) \
        + np.einsum("i,ij,ik->jk", vol / 20.0, p3, p3) + np.einsum("i,ij,ik->jk", vol / 20.0, s, s)
    centroid_rel = first / volume
    central = second - volume * np.outer(centroid_rel, centroid_rel)
    return volume, centroid_rel + origin, central


def inertia_axes(vertices, faces):
    """Full axis lengths (a >= b >= c) of the uniform ellipsoid with the same volume-normalised
    second moments as the polyhedron: 2 sqrt(5 lambda)."""
    volume, _, central = polyhedron_moments(vertices, faces)
    lam = np.sort(np.linalg.eigvalsh(central / volume))[::-1]
    return tuple(2.0 * math.sqrt(5.0 * max(x, 0.0)) for x in lam)


def measure(model: ShapeModel, unit_to_km: float = 1.0) -> dict:
    """Volume, volume-equivalent diameter and both kinds of axes, in km (the file's unit times
    ``unit_to_km``)."""
    volume, _, _ = polyhedron_moments(model.vertices, model.faces)
    inertia = inertia_axes(model.vertices, model.faces)
    caliper = remnants.caliper_axes(model.vertices)
    k = unit_to_km
    out = {"volume_km3": volume * k**3, "diameter_km": (6.0 * volume / math.pi) ** (1 / 3) * k}
    for name, (a, b, c) in (("inertia", inertia), ("caliper", caliper)):
        out[name] = {"a_km": a * k, "b_km": b * k, "c_km": c * k, "b_a": b / a, "c_a": c / a}
    return out


def read_folder(folder, manifest="manifest.csv") -> list:
    """Every model of a folder with a manifest (columns number, name, file, original_reference,
    licence, units, diameter_km_source): one dict per model with the manifest row, its
    measurements and ``scale``, how its lengths were put in km:

    - ``units`` starting with "km" (or "m"): the file's coordinates as they are;
    - "arbitrary" (unscaled convex lightcurve-inversion models): scaled so that the
      volume-equivalent diameter is ``diameter_km_source`` when the manifest gives one,
      otherwise lengths are NaN (the axis ratios do not depend on the scale)."""
    folder = Path(folder)
    rows = []
    with (folder / manifest).open(newline="") as handle:
        for row in csv.DictReader(handle):
            unit = (row.get("units") or "km").strip()
            model = read_damit(folder / row["file"])
            if unit.startswith("km"):
                factor, scale = 1.0, "file units (km)"
            elif unit == "m" or unit.startswith("m "):
                factor, scale = 1e-3, "file units (m)"
            elif unit.startswith("arbitrary"):
                d_source = (row.get("diameter_km_source") or "").strip()
                d_model = measure(model)["diameter_km"]
                if d_source:
                    factor, scale = float(d_source) / d_model, "scaled to diameter_km_source"
                else:
                    factor, scale = math.nan, "unscaled: ratios only"
            else:
                raise MeshError(f"{row['file']}: unit {unit!r} is not km, m or arbitrary")
            rows.append({**row, **measure(model, factor), "scale": scale})
    return rows


TABLE_COLUMNS = ("number", "name", "diameter_km", "a_km", "b_km", "c_km", "b_a", "c_a", "method",
                 "reference", "licence", "file", "scale", "volume_km3")


def build_table(folder, out_path) -> int:
    """Writes the derived table (two rows per model: ``inertia`` and ``caliper``) of every model
    of ``folder`` to ``out_path`` (CSV); returns the number of models."""
    rows = read_folder(folder)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)

    def fmt(x):
        return "" if isinstance(x, float) and math.isnan(x) else (f"{x:.6g}" if isinstance(x, float) else x)

    with out_path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(TABLE_COLUMNS)
        for r in rows:
            for method in ("inertia", "caliper"):
                m = r[method]
                writer.writerow([fmt(v) for v in (
                    r["number"], r["name"], r["diameter_km"], m["a_km"], m["b_km"], m["c_km"],
                    m["b_a"], m["c_a"], method, r["original_reference"], r["licence"], r["file"],
                    r["scale"], r["volume_km3"])])
    return len(rows)


#: LCDB orbital groups counted as main belt (the MB zones and the main-belt families; Hildas,
#: Trojans, NEAs, Mars crossers, Centaurs, TNOs and comets are not; see LCDB README "FAMILY")
MAIN_BELT_GROUPS = ("MB-I", "MB-IC", "MB-M", "MB-MC", "MB-O", "MB-OC", "BAP", "EOS", "ERI", "EUN",
                    "FLOR", "H", "KAR", "KOR", "NYSA", "PHO", "THM", "V")


def lightcurve_constraints(lcdb_csv, min_diameter_km: float = 80.0) -> list:
    """Upper bounds on b/a of large main-belt asteroids from their lightcurve amplitudes (LCDB,
    Warner, Harris & Pravec 2009, 2020 release; the CSV copy of its F-D basic table).

    For a triaxial body seen equator-on the amplitude is A = 2.5 log10(a / b), so
    b/a = 10^(-0.4 A_max); any other aspect gives a smaller amplitude, so 10^(-0.4 A_max) is an
    upper bound on b/a (larger amplitudes at high phase angles make it tighter than the truth:
    the phase-angle caveat; amplitudes are not corrected here). One row per object with
    D > min_diameter_km, a main-belt group and a maximum amplitude."""
    rows = []
    with Path(lcdb_csv).open(newline="") as handle:
        for r in csv.DictReader(handle):
            try:
                d = float(r["diameter_km"])
                amp = float(r["amp_max_mag"])
            except (TypeError, ValueError):
                continue
            if d <= min_diameter_km or r["family"].strip() not in MAIN_BELT_GROUPS:
                continue
            rows.append({"number": r["number"], "name": r["name"], "diameter_km": d,
                         "amp_max_mag": amp, "b_a_max": 10.0 ** (-0.4 * amp),
                         "quality": r["U"], "family": r["family"]})
    return rows


def lcdb_diameters(lcdb_csv) -> dict:
    """{asteroid number: LCDB diameter (km)}: the size of models that are unscaled."""
    out = {}
    with Path(lcdb_csv).open(newline="") as handle:
        for r in csv.DictReader(handle):
            try:
                out[r["number"].strip()] = float(r["diameter_km"])
            except (TypeError, ValueError):
                continue
    return out


def shape_statistics(rows, method="inertia", min_diameter_km: float = 80.0,
                     fallback_diameters: dict | None = None) -> dict:
    """Of the models measured by ``read_folder`` / the shipped table (one row per model and
    method) with D > min_diameter_km: how many, the fraction with c/a < 0.6, and the b/a and c/a
    values (one model per asteroid: the first listed). A model without a size (an unscaled
    convex model) takes its asteroid's diameter from ``fallback_diameters`` (e.g.
    ``lcdb_diameters``) when given."""
    seen, b_a, c_a, names = set(), [], [], []
    for r in rows:
        m = r[method] if method in r else r
        if "method" in r and r["method"] != method:
            continue
        d = float(r["diameter_km"]) if r["diameter_km"] not in ("", None) else math.nan
        if not d == d and fallback_diameters:
            d = fallback_diameters.get(str(r["number"]).strip(), math.nan)
        key = r["number"] if r["number"] not in ("unnumbered", "") else r["name"]
        if not d > min_diameter_km or key in seen:
            continue
        seen.add(key)
        b_a.append(float(m["b_a"]))
        c_a.append(float(m["c_a"]))
        names.append(r["name"])
    c = np.array(c_a)
    return {"count": len(names), "fraction_c_a_below_0_6": float(np.mean(c < 0.6)) if len(c) else math.nan,
            "b_a": b_a, "c_a": c_a, "names": names, "method": method}


#: the derived observed-shape table in the project folder (``pyexp observed build`` writes it)
LOCAL_SHAPES_TABLE = Path("catalog") / "observed_shapes.csv"
#: the DAMIT models the table is built from, seen from the project folder
DEFAULT_SHAPES_FOLDER = Path("..") / "shared" / "data" / "asteroid-shapes"
#: the LCDB F-D basic table (CSV), seen from the project folder
DEFAULT_LCDB = DEFAULT_SHAPES_FOLDER / "lcdb" / "lcdb_fd_basic_2020Mar25.csv"


def beside_project(relative) -> Path:
    """A default path written from the project folder (``DEFAULT_LCDB``,
    ``DEFAULT_SHAPES_FOLDER``): from the working folder where it is there, else from the
    project folder this package lies in (a checkout, an editable install), so that a command
    run from another folder finds the same data; else as given (the caller says it is missing)."""
    relative = Path(relative)
    if relative.exists() or relative.is_absolute():
        return relative
    from_project = (Path(__file__).resolve().parent.parent / relative).resolve()
    return from_project if from_project.exists() else relative


def shapes_table(given=None):
    """Where the observed-shape table is: ``given``; else the project's
    catalog/observed_shapes.csv when the working folder is the project folder (a table just
    rebuilt there wins); else the copy installed with the package. The installed copy is an
    importlib.resources object (it has is_file, open and read_bytes like a Path), because under
    an editable install it need not be a plain file on disk."""
    if given:
        return Path(given)
    if LOCAL_SHAPES_TABLE.is_file():
        return LOCAL_SHAPES_TABLE
    from importlib import resources  # noqa: PLC0415

    return resources.files("pyexp").joinpath("data", "observed_shapes.csv")


def read_shapes_table(table) -> list:
    """The rows of an observed-shape table (``shapes_table``); FileNotFoundError naming it and
    how to make it when it is not there."""
    if not table.is_file():
        raise FileNotFoundError(f"no observed-shape table {table} (pass --shapes; in the project "
                                "folder `pyexp observed build` writes it; otherwise reinstall pyexp)")
    with table.open("r", newline="") as handle:
        return list(csv.DictReader(handle))


def unsized_models(rows) -> list:
    """'NUMBER NAME' of the models without a size of their own (unscaled convex models): they
    take it from the LCDB, so without the LCDB they drop out of the statistics by diameter."""
    return sorted({f"{r.get('number', '?')} {r.get('name', '?')}" for r in rows
                   if r.get("diameter_km") in ("", None)})


def summary(rows, lcdb=None, min_diameter_km: float = 80.0) -> dict:
    """What ``pyexp observed stats`` reports: per axis method (``inertia``, ``caliper``), the
    count of models with D > min_diameter_km, the fraction with c/a < 0.6 and the 10/25/50/75/90
    percentiles of b/a and c/a (None where a method has no models); with an LCDB table, the
    lightcurve bounds on b/a (count, median bound, fraction of bounds below 0.8)."""
    sizes = lcdb_diameters(lcdb) if lcdb else None
    out = {"min_diameter_km": min_diameter_km, "methods": {}, "lightcurves": None}
    for method in ("inertia", "caliper"):
        st = shape_statistics(rows, method, min_diameter_km, sizes)
        if not st["count"]:
            out["methods"][method] = None
            continue
        pct = [10, 25, 50, 75, 90]
        out["methods"][method] = {
            "count": st["count"], "fraction_c_a_below_0_6": st["fraction_c_a_below_0_6"],
            "percentiles": pct, "b_a_percentiles": np.percentile(st["b_a"], pct).tolist(),
            "c_a_percentiles": np.percentile(st["c_a"], pct).tolist()}
    if lcdb:
        bounds = np.array([r["b_a_max"] for r in lightcurve_constraints(lcdb, min_diameter_km)])
        out["lightcurves"] = {"count": len(bounds),
                              "median_b_a_bound": float(np.median(bounds)) if len(bounds) else math.nan,
                              "fraction_bound_below_0_8": float(np.mean(bounds < 0.8)) if len(bounds) else math.nan}
    return out


def format_summary(report: dict) -> str:
    """``summary``'s report as the text ``pyexp observed stats`` prints."""
    d = f"D > {report['min_diameter_km']:g} km"
    lines = []
    for method, st in report["methods"].items():
        if st is None:                 # a table may hold one method only
            lines.append(f"{method}: no models with {d}")
            continue
        lines.append(f"{method}: {st['count']} asteroids with {d}; fraction with "
                     f"c/a < 0.6: {st['fraction_c_a_below_0_6']:.2f}")
        for axis in ("b_a", "c_a"):
            values = ", ".join(f"{x:.2f}" for x in st[f"{axis}_percentiles"])
            lines.append(f"  {axis.replace('_', '/')} percentiles 10/25/50/75/90: {values}")
    lc = report["lightcurves"]
    if lc is not None:
        lines.append(f"lightcurves (LCDB): {lc['count']} main-belt asteroids with {d}; "
                     f"b/a <= 10^(-0.4 A_max): median bound {lc['median_b_a_bound']:.2f}, "
                     f"fraction with bound < 0.8: {lc['fraction_bound_below_0_8']:.2f} "
                     "(equator-on assumption; high phase angles exaggerate amplitudes)")
    return "\n".join(lines)
