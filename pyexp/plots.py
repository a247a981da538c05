"""Figures (PNG, and PDF on request; matplotlib without a display): the largest remnant of a
snapshot, maps of outcomes over (v_imp, theta_imp) from the catalogue, and the comparison of
simulated shapes with observed asteroids."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import remnants, snapshots

__all__ = ["remnant_figure", "outcome_maps", "comparison_figure", "snapshot_figure", "sequence_figure",
           "resolution_figure", "snapshot_run", "snapshot_title", "read_catalogue_export",
           "CLASS_MARKERS", "NO_LCDB_NOTE", "hit_and_run_edges", "grid_edges"]


def remnant_figure(snapshot_path, out_path, m_target: float, title: str = "") -> dict:
    """Two projections (x-y and x-z) of a snapshot's particles within 3 radii of the largest
    remnant, the largest remnant in colour by damage and the rest in grey, with a scale bar;
    writes ``out_path`` (PNG) and returns the outcome measured on the snapshot."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    data = snapshots.read_snapshot_arrays(snapshot_path)
    x, m = data["Coordinates"], data["Masses"]
    h = float(data["SmoothingLengths"][0])
    labels = remnants.friends_of_friends(x, remnants.LINKING_FACTOR * h)
    masses = np.bincount(labels, weights=m)
    largest = labels == int(np.argmax(masses))
    outcome = remnants.outcome(x, m, m_target=m_target, h=h)
    centre = np.average(x[largest], axis=0, weights=m[largest])
    rel = (x - centre) / 1e3                                   # km
    extent = max(3.0 * np.abs(rel[largest]).max(), 1.0)
    near = np.all(np.abs(rel) < extent, axis=1)
    damage = data["Damage"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), constrained_layout=True)
    for ax, (i, j, name) in zip(axes, [(0, 1, "x-y"), (0, 2, "x-z")]):
        rest = near & ~largest
        ax.scatter(rel[rest, i], rel[rest, j], s=2, c="0.7", label="other particles")
        sc = ax.scatter(rel[largest, i], rel[largest, j], s=4, c=damage[largest], cmap="magma",
                        vmin=0.0, vmax=1.0, label="largest remnant")
        ax.set_aspect("equal")
        ax.set_xlim(-extent, extent)
        ax.set_ylim(-extent, extent)
        ax.set_xlabel(f"{'xyz'[i]} (km)")
        ax.set_ylabel(f"{'xyz'[j]} (km)")
        ax.set_title(f"{name} projection")
        bar = 10 ** np.floor(np.log10(extent))
        ax.plot([-0.9 * extent, -0.9 * extent + bar], [-0.9 * extent] * 2, "k-", lw=3)
        ax.text(-0.9 * extent + bar / 2, -0.85 * extent, f"{bar:g} km", ha="center")
    fig.colorbar(sc, ax=axes, label="damage D", shrink=0.8)
    axes[0].legend(loc="upper right", fontsize=8, markerscale=3)
    fig.suptitle((title + "\n" if title else "")
                 + f"t = {data['Time']:.4g} s: M_lr/M_target = {outcome.m_lr_ratio:.3f}, "
                   f"b/a = {outcome.b_a:.2f}, c/a = {outcome.c_a:.2f}, {outcome.shape_class}")
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return outcome.as_dict()


#: the LCDB table that ``pyexp plot compare`` and ``pyexp observed stats`` read (``--lcdb``)
LCDB_TABLE = "lcdb_fd_basic_2020Mar25.csv"

CLASS_MARKERS = {"bilobed": ("o", "tab:blue"), "spherical": ("s", "tab:green"),
                 "flat": ("v", "tab:orange"), "elongated": ("D", "tab:red"),
                 "hemispherical": ("^", "tab:purple"), "super-catastrophic": ("*", "tab:brown"),
                 "unclassified": ("P", "0.5")}


def _plt():
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def outcome_maps(rows, out_path, v_esc: float, title: str = "", pdf: bool = False) -> Path:
    """Maps over (v_imp, theta_imp) of catalogue rows (``Catalogue.final_table``): M_lr/M_target,
    b/a, c/a (colours) and the shape class (markers), with the curves of the study overlaid
    (v_imp = 1.6 v_esc, theta_imp = 30 deg, v_imp sin(theta_imp) = 0.5 v_esc, and the
    M_lr = 0.4 M_target threshold, drawn between neighbouring runs: ``grid_edges``). Runs
    that are not done, or done without an outcome, are drawn as grey crosses labelled by
    their status: never dropped."""
    plt = _plt()
    done = [r for r in rows if r["status"] == "done" and r.get("m_lr_ratio") is not None]
    missing = [r for r in rows if r not in done]
    fig, axes = plt.subplots(2, 2, figsize=(11, 9), constrained_layout=True)
    v_all = [r["v_imp"] for r in rows] or [1.0]
    vmax = max(v_all) * 1.1
    for ax, (key, label) in zip(axes.flat[:3], [("m_lr_ratio", "M_lr / M_target"),
                                                ("b_a", "b/a"), ("c_a", "c/a")]):
        pts = [r for r in done if r.get(key) is not None]
        if pts:
            sc = ax.scatter([r["v_imp"] for r in pts], [r["theta_imp"] for r in pts],
                            c=[r[key] for r in pts], cmap="viridis", s=90, edgecolors="k",
                            vmin=0.0, vmax=2.0 if key == "m_lr_ratio" else 1.0)
            fig.colorbar(sc, ax=ax, label=label)
        ax.set_title(label)
    ax = axes.flat[3]
    for cls, (marker, colour) in CLASS_MARKERS.items():
        pts = [r for r in done if r.get("shape_class") == cls]
        if pts:
            ax.scatter([r["v_imp"] for r in pts], [r["theta_imp"] for r in pts], marker=marker,
                       color=colour, s=90, edgecolors="k", label=cls)
    ax.set_title("shape class")
    # the super-catastrophic threshold of Table 1 between neighbouring points that were run
    super_catastrophic_edges = grid_edges(
        {(r["v_imp"], r["theta_imp"]): r["m_lr_ratio"] for r in done},
        remnants.SUPER_CATASTROPHIC_MASS_RATIO, [r["v_imp"] for r in rows],
        [r["theta_imp"] for r in rows])
    for ax in axes.flat:
        if missing:
            ax.scatter([r["v_imp"] for r in missing], [r["theta_imp"] for r in missing], marker="x",
                       color="0.5", s=60, label="not done (" + ", ".join(sorted({r["status"] for r in missing})) + ")")
        theta = np.linspace(1.0, 89.0, 200)
        ax.axvline(1.6 * v_esc, color="k", ls="--", lw=1, label="v_imp = 1.6 v_esc")
        ax.axhline(30.0, color="k", ls=":", lw=1, label="theta_imp = 30 deg")
        ax.plot(0.5 * v_esc / np.sin(np.radians(theta)), theta, "k-.", lw=1,
                label="v_imp sin(theta_imp) = 0.5 v_esc")
        _draw_edges(ax, super_catastrophic_edges, "r", 1.5, "M_lr = 0.4 M_target")
        ax.set_xlim(0, vmax)
        ax.set_ylim(0, 50)
        ax.set_xlabel("v_imp (m/s)")
        ax.set_ylabel("theta_imp (deg)")
        top = ax.secondary_xaxis("top", functions=(lambda v: v / v_esc, lambda r: r * v_esc))
        top.set_xlabel("v_imp / v_esc")
    # below the maps, outside every axes: inside the class map it hid the fast oblique corner
    # of the grid
    handles, labels = axes.flat[3].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=8)
    fig.suptitle(title or f"{len(done)} runs done, {len(missing)} not")
    return _save(fig, plt, out_path, pdf)


def flat_fraction(rows, limit: float = 0.6) -> tuple:
    """(fraction with c/a < ``limit``, how many) of the simulated largest remnants in ``rows``
    that have a shape: super-catastrophic and unclassified remnants (too few particles for
    axes, or none measured) are left out, as the observed sample holds only large bodies.
    (NaN, 0) when none is left."""
    c_a = [r["c_a"] for r in rows if r.get("c_a") is not None and math.isfinite(r["c_a"])
           and r.get("shape_class") not in ("super-catastrophic", "unclassified", None)]
    return (sum(c < limit for c in c_a) / len(c_a) if c_a else math.nan), len(c_a)


def comparison_figure(sim_rows, observed_stats, lightcurve_rows, out_path, pdf: bool = False) -> Path:
    """Simulated largest remnants by shape class over the observed shapes on the (b/a, c/a)
    plane (the same inertia-axis method on both sides), with the lightcurve upper bounds on b/a
    of large main-belt asteroids as a histogram along the b/a axis."""
    plt = _plt()
    fig, (ax, hx) = plt.subplots(2, 1, figsize=(7, 9), height_ratios=[3, 1], sharex=True,
                                 constrained_layout=True)
    ax.scatter(observed_stats["b_a"], observed_stats["c_a"], s=40, color="0.6", edgecolors="k",
               label=f"observed, D > 80 km ({observed_stats['count']} models)")
    for cls, (marker, colour) in CLASS_MARKERS.items():
        pts = [r for r in sim_rows if r.get("shape_class") == cls and r.get("b_a") is not None]
        if pts:
            ax.scatter([r["b_a"] for r in pts], [r["c_a"] for r in pts], marker=marker, color=colour,
                       s=70, edgecolors="k", label=f"simulated: {cls} ({len(pts)})")
    ax.plot([0, 1], [0, 1], "k-", lw=0.8)
    ax.axhline(0.6, color="k", ls=":", lw=1)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("c/a")
    fraction, count = flat_fraction(sim_rows)
    sim_text = f", simulated: {fraction:.2f} of {count}" if count else ""
    ax.set_title(f"fraction with c/a < 0.6: observed {observed_stats['fraction_c_a_below_0_6']:.2f}"
                 f"{sim_text}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    bounds = [r["b_a_max"] for r in lightcurve_rows]
    hx.hist(bounds, bins=np.linspace(0, 1, 26), color="0.6", edgecolor="k")
    if not bounds:                 # say what is missing where it is missing, not only on stderr
        hx.text(0.5, 0.5, NO_LCDB_NOTE, transform=hx.transAxes, ha="center", va="center",
                fontsize=8, bbox={"facecolor": "lightyellow", "edgecolor": "0.5"})
        hx.set_yticks([])
    hx.set_xlabel("b/a (histogram: lightcurve upper bound 10^(-0.4 A_max), LCDB, D > 80 km)")
    hx.set_ylabel("asteroids")
    return _save(fig, plt, out_path, pdf)


#: what the comparison figure says in its lightcurve panel when it was given no LCDB rows
NO_LCDB_NOTE = (f"No lightcurve bounds: the LCDB table {LCDB_TABLE} was not found.\n"
                "It is the Asteroid Lightcurve Database's F-D basic table (Warner et al.) as CSV,\n"
                "in ../shared/data/asteroid-shapes/lcdb/ beside the project; pass its path\n"
                "with --lcdb. Without it, shape models that have no size of their own\n"
                "(unscaled convex models) are left out of the observed points as well.")


_PROJECTIONS = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}


#: the colours of the bodies, by BodyIDs (0: the target, 1: the impactor; the impact set-up
#: makes two bodies, pyexp.ic.impact), one colour each so that the mixing of the two shows;
#: damage and density are continuous scales
BODY_COLOURS = ("tab:blue", "tab:red")
BODY_NAMES = ("target", "impactor")
#: the colour bar's label of each colouring (the body colouring's bar names the bodies instead)
_COLOUR_LABELS = {"body": None, "damage": "damage D", "density": "density (kg/m^3)"}


def _check_colour_by(colour_by) -> None:
    if colour_by not in _COLOUR_LABELS:
        raise ValueError(f"colour_by = {colour_by!r} must be body, damage or density")


def _colour_scale(colour_by) -> dict:
    """scatter's colour arguments for ``colour_by``."""
    if colour_by == "body":
        from matplotlib.colors import ListedColormap  # noqa: PLC0415
        return {"cmap": ListedColormap(BODY_COLOURS), "vmin": -0.5,
                "vmax": len(BODY_COLOURS) - 0.5}
    if colour_by == "damage":
        return {"cmap": "magma", "vmin": 0.0, "vmax": 1.0}
    return {"cmap": "viridis"}


def _colour_bar(fig, sc, axes, colour_by, **kwargs):
    """The colour bar of a snapshot figure; for ``body`` one labelled swatch per body."""
    if colour_by != "body":
        return fig.colorbar(sc, ax=axes, label=_COLOUR_LABELS[colour_by], **kwargs)
    bar = fig.colorbar(sc, ax=axes, **kwargs)
    bar.set_ticks(range(len(BODY_NAMES)), labels=BODY_NAMES)
    return bar


def _snapshot_panel(ax, data, colour_by, along, extent=None):
    i, j = _PROJECTIONS[along]
    x = data["Coordinates"] / 1e3
    centre = np.average(x, axis=0, weights=data["Masses"])
    rel = x - centre
    values = {"body": data["BodyIDs"], "damage": data["Damage"],
              "density": data["Densities"]}[colour_by]
    order = np.argsort(rel[:, 3 - i - j])          # far particles first
    sc = ax.scatter(rel[order, i], rel[order, j], c=values[order], s=3,
                    **_colour_scale(colour_by))
    if extent is None:
        extent = float(np.percentile(np.abs(rel[:, [i, j]]), 99)) * 1.2 or 1.0
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[i]} (km)")
    ax.set_ylabel(f"{'xyz'[j]} (km)")
    bar = 10 ** np.floor(np.log10(extent))
    ax.plot([-0.9 * extent, -0.9 * extent + bar], [-0.9 * extent] * 2, "k-", lw=3)
    ax.text(-0.9 * extent + bar / 2, -0.84 * extent, f"{bar:g} km", ha="center", fontsize=8)
    ax.set_title(f"t = {data['Time']:.4g} s", fontsize=9)
    return sc, extent


def snapshot_run(snapshot_path) -> dict:
    """What run a snapshot belongs to: ``run_id``, ``v_imp`` (m/s), ``theta_imp`` (deg) and
    ``n`` (particles), each None where nothing says it. Sources, the first that has a value: the
    snapshot's own ``/Parameters`` (the resolved configuration a run stores in its info, with the
    run id; the impact set-up's info, with the particles actually made), then the run's
    ``run.json`` (the snapshot's folder's parent), then, for the run id only, the name of that
    run directory (WORKSPACE/RUN_ID/snapshots/snap_*.hdf5)."""
    import json  # noqa: PLC0415

    import h5py  # noqa: PLC0415

    path = Path(snapshot_path)
    found = {"run_id": None, "v_imp": None, "theta_imp": None, "n": None}

    def offer(key, value):
        if found[key] is None and value is not None:
            found[key] = value

    try:
        with h5py.File(path, "r") as f:
            info = json.loads(f["Parameters"].attrs["json"]).get("info") or {}
    except (OSError, KeyError, ValueError):
        info = {}
    config = info.get("config") or {}
    impact = info.get("impact") or {}
    offer("run_id", config.get("run_id"))
    offer("v_imp", impact.get("v_imp_m_s"))
    offer("theta_imp", impact.get("theta_imp_deg"))
    offer("n", impact.get("n_particles"))
    imp = config.get("impact") or {}
    offer("v_imp", imp.get("v_imp"))
    offer("theta_imp", imp.get("theta_imp"))
    offer("n", imp.get("n_total"))
    run_dir = path.parent.parent if path.parent.name == "snapshots" else None
    if run_dir is not None:
        try:
            record = json.loads((run_dir / "run.json").read_text())
        except (OSError, ValueError):
            record = {}
        for key, name in (("run_id", "run_id"), ("v_imp", "v_imp"), ("theta_imp", "theta_imp"),
                          ("n", "n_particles")):
            offer(key, record.get(name))
        offer("run_id", run_dir.name)
    return found


def snapshot_title(snapshot_path) -> str:
    """The title of a snapshot's figure: its run id and impact conditions, as far as known
    (``snapshot_run``); the time is in each panel's own title."""
    r = snapshot_run(snapshot_path)
    parts = [f"run {r['run_id']}" if r["run_id"] else f"snapshot {Path(snapshot_path).name}"]
    conditions = [f"{label} = {r[key]:g}{unit}" for key, label, unit in
                  (("v_imp", "v_imp", " m/s"), ("theta_imp", "theta_imp", " deg"), ("n", "N", ""))
                  if r[key] is not None]
    return ": ".join([parts[0], ", ".join(conditions)]) if conditions else parts[0]


def snapshot_figure(snapshot_path, out_path, colour_by="damage", along="z", pdf=False) -> Path:
    """The particles of one snapshot projected along ``along`` (x, y or z), coloured by
    ``body``, ``damage`` or ``density`` (kg/m^3), with a scale bar; titled with the run id and
    the impact conditions (``snapshot_title``) and the time."""
    from . import snapshots  # noqa: PLC0415

    _check_colour_by(colour_by)
    if along not in _PROJECTIONS:
        raise ValueError(f"along = {along!r} must be x, y or z")
    plt = _plt()
    data = snapshots.read_snapshot_arrays(snapshot_path)
    fig, ax = plt.subplots(figsize=(6.5, 5.5), constrained_layout=True)
    sc, _ = _snapshot_panel(ax, data, colour_by, along)
    _colour_bar(fig, sc, ax, colour_by)
    fig.suptitle(snapshot_title(snapshot_path), fontsize=10)
    return _save(fig, plt, out_path, pdf)


def sequence_figure(snapshot_paths, out_path, colour_by="damage", along="z", pdf=False,
                    extent_km: float | None = None) -> Path:
    """A time sequence of a run: one panel per snapshot (t = 0 ... end), all on one scale:
    +-``extent_km`` about the centre of mass, or (None) the widest panel's 99th percentile of
    the particles' distances, which at late times is set by the debris."""
    from . import snapshots  # noqa: PLC0415

    _check_colour_by(colour_by)
    plt = _plt()
    paths = list(snapshot_paths)
    if not paths:
        raise ValueError("no snapshots to draw")
    datas = [snapshots.read_snapshot_arrays(p) for p in paths]
    cols = min(3, len(datas))
    rows = int(math.ceil(len(datas) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.8 * rows), constrained_layout=True,
                             squeeze=False)
    if extent_km is not None and not (math.isfinite(extent_km) and extent_km > 0):
        raise ValueError(f"extent {extent_km} km must be a positive number")
    extent = extent_km or max(_snapshot_panel(ax, d, colour_by, along)[1]
                              for ax, d in zip(axes.flat, datas))
    for ax in axes.flat:
        ax.cla()
    sc = None
    for ax, d in zip(axes.flat, datas):
        sc, _ = _snapshot_panel(ax, d, colour_by, along, extent)
    for ax in list(axes.flat)[len(datas):]:
        ax.axis("off")
    _colour_bar(fig, sc, axes, colour_by, shrink=0.8)
    fig.suptitle(snapshot_title(paths[-1]))
    return _save(fig, plt, out_path, pdf)


def resolution_figure(rows, out_path, pdf=False) -> Path:
    """M_lr / M_target, b/a and c/a against the particle number for runs of one impact
    condition (catalogue rows); several seeds at one N show as several points."""
    plt = _plt()
    done = [r for r in rows if r.get("m_lr_ratio") is not None]
    if not done:
        raise ValueError("no finished runs with an outcome to draw")
    fig, axes = plt.subplots(1, 3, figsize=(12, 4), constrained_layout=True)
    n = np.array([r["n_particles"] for r in done], float)
    for ax, (key, label) in zip(axes, [("m_lr_ratio", "M_lr / M_target"), ("b_a", "b/a"), ("c_a", "c/a")]):
        y = np.array([r[key] if r[key] is not None else np.nan for r in done], float)
        ax.plot(n, y, "o", ms=7, mec="k")
        order = np.argsort(n)
        ax.plot(n[order], y[order], "-", color="0.6", zorder=0)
        ax.set_xscale("log")
        # ticks at the resolutions run, written out: log-axis minor labels overprint each other
        ticks = np.unique(n)
        ax.set_xticks(ticks, [f"{t:,.0f}" for t in ticks], rotation=30 if len(ticks) > 4 else 0)
        ax.minorticks_off()
        ax.set_xlabel("particles N")
        ax.set_ylabel(label)
        ax.set_ylim(0, 2.1 if key == "m_lr_ratio" else 1.02)
        if key == "m_lr_ratio":     # the mass band that makes a b/a, c/a < 0.7 remnant bilobed
            centre, tol = remnants.MERGER_MASS_RATIO, remnants.BILOBED_MASS_TOLERANCE
            ax.axhspan(centre - tol, centre + tol, color="0.85", zorder=-1, label="bilobed band (Table 1)")
            ax.legend(loc="lower right", fontsize=8)
        else:                       # the axis-ratio threshold of Table 1
            ax.axhline(remnants.AXIS_RATIO_THRESHOLD, color="0.5", ls=":", lw=1)
        if key == "b_a":            # the class, where a reader looks for the shape
            for x, yv, r in zip(n, y, done):
                if r.get("shape_class"):
                    ax.annotate(r["shape_class"], (x, yv if np.isfinite(yv) else 0.0), xytext=(0, 9),
                                textcoords="offset points", ha="center", fontsize=8, rotation=90,
                                va="bottom")
    r0 = done[0]
    fig.suptitle(f"resolution study: v_imp = {r0['v_imp']:g} m/s, theta_imp = {r0['theta_imp']:g} deg")
    return _save(fig, plt, out_path, pdf)


def read_catalogue_export(path) -> list[dict]:
    """The rows of a catalogue written by ``pyexp catalog export FILE.csv`` (or ``.json``), e.g.
    the first atlas's ``analysis/atlas/first-atlas-2000/atlas.csv``, typed as ``Catalogue.final_table`` gives them, so
    that ``outcome_maps``, ``comparison_figure`` and ``resolution_figure`` redraw a study's
    figures from the table alone, without its run directories: empty cells are None, a column
    of the catalogue takes its type there (``catalogue.RUN_COLUMNS``, ``OUTCOME_COLUMNS``: a run
    id or revision stays text even where it looks like a number), any other is int or float
    where it reads as one."""
    import csv  # noqa: PLC0415
    import json  # noqa: PLC0415

    from .catalogue import OUTCOME_COLUMNS, RUN_COLUMNS  # noqa: PLC0415

    path = Path(path)
    if path.suffix.lower() == ".json":
        return json.loads(path.read_text())
    kinds = {**dict(OUTCOME_COLUMNS), **dict(RUN_COLUMNS)}

    def typed(column, text):
        if text == "" or text is None:
            return None
        for kind in ((kinds[column],) if column in kinds else ()) + (int, float):
            try:
                return kind(text)
            except ValueError:
                pass
        return text

    with path.open(newline="") as handle:
        return [{k: typed(k, v) for k, v in row.items()} for row in csv.DictReader(handle)]


def _study_curves(ax, v_esc):
    theta = np.linspace(1.0, 89.0, 200)
    ax.axvline(1.6 * v_esc, color="k", ls="--", lw=1, label="v_imp = 1.6 v_esc")
    ax.axhline(30.0, color="k", ls=":", lw=1, label="theta_imp = 30 deg")
    ax.plot(0.5 * v_esc / np.sin(np.radians(theta)), theta, "k-.", lw=1,
            label="v_imp sin(theta_imp) = 0.5 v_esc")


def _grid_axes(ax, points, v_esc):
    vmax = max([p.v_imp for p in points] or [1.0]) * 1.1
    ax.set_xlim(0, vmax)
    ax.set_ylim(0, max([p.theta_imp for p in points] or [45.0]) + 5)
    ax.set_xlabel("v_imp (m/s)")
    ax.set_ylabel("theta_imp (deg)")
    top = ax.secondary_xaxis("top", functions=(lambda v: v / v_esc, lambda r: r * v_esc))
    top.set_xlabel("v_imp / v_esc")


def grid_edges(values: dict, level: float, vs=None, thetas=None) -> list:
    """Where a quantity crosses ``level`` on the (v_imp, theta_imp) grid, as cell edges: for
    every two neighbouring grid points (next in v_imp at the same theta, or next in theta at
    the same v_imp) that both have a value (``values[(v_imp, theta)]``), one below ``level``
    and one at or above it, the segment ((x0, y0), (x1, y1)) halfway between them, one grid
    spacing long. Points without a value break no edge, so a partly computed grid shows the
    crossing only where it is known (a contour interpolated over the gaps would invent it).
    ``vs``, ``thetas``: the grid's values (default: those of ``values``)."""
    vs = sorted(set(vs) if vs is not None else {v for v, _ in values})
    ts = sorted(set(thetas) if thetas is not None else {t for _, t in values})
    above = {k: val >= level for k, val in values.items() if val is not None and math.isfinite(val)}
    dt = 0.5 * ((ts[1] - ts[0]) if len(ts) > 1 else 1.0)
    dv = 0.5 * ((vs[1] - vs[0]) if len(vs) > 1 else 1.0)
    edges = []
    for i, v in enumerate(vs):
        for j, t in enumerate(ts):
            here = above.get((v, t))
            if here is None:
                continue
            if i + 1 < len(vs) and above.get((vs[i + 1], t), here) != here:
                x = 0.5 * (v + vs[i + 1])
                edges.append(((x, t - dt), (x, t + dt)))
            if j + 1 < len(ts) and above.get((v, ts[j + 1]), here) != here:
                y = 0.5 * (t + ts[j + 1])
                edges.append(((v - dv, y), (v + dv, y)))
    return edges


def hit_and_run_edges(points) -> list:
    """The merging / hit-and-run transition (``grid_edges`` of the hit-and-run flag at each
    point's finest resolution) over the grid of ``points`` (``pyexp.atlas.PointStatus``)."""
    flags = {(p.v_imp, p.theta_imp): float(bool(p.outcomes[p.finest_n]["hit_and_run"]))
             for p in points
             if p.classes and p.outcomes[p.finest_n].get("hit_and_run") is not None}
    return grid_edges(flags, 0.5, [p.v_imp for p in points], [p.theta_imp for p in points])


def _draw_edges(ax, edges, colour, width, label):
    for (x0, y0), (x1, y1) in edges:
        ax.plot([x0, x1], [y0, y1], color=colour, lw=width, solid_capstyle="butt")
    if edges:
        ax.plot([], [], color=colour, lw=width, label=label)


def _hit_and_run_boundary(ax, points):
    """Draws ``hit_and_run_edges`` (nothing where no two neighbours differ)."""
    _draw_edges(ax, hit_and_run_edges(points), "tab:cyan", 2.5, "merging | hit-and-run")


def atlas_figures(points, out_dir, v_esc: float, ladder, observed_stats=None, lightcurve_rows=(),
                  pdf: bool = False) -> list:
    """The converged atlas's figures (``pyexp.atlas``) in ``out_dir``: ``class_map.png`` (the
    class at the finest resolution run, hollow where not converged, the merging / hit-and-run
    transition and the study's curves), ``convergence.png`` (the finest N of each point and
    whether its class converged), ``maps.png`` (M_lr / M_target, b/a, c/a and class at the finest
    N, as ``outcome_maps``) and, given ``observed_stats``, ``compare.png`` (the remnants at the
    finest N over the observed shapes, both fractions with c/a < 0.6 in the title)."""
    plt = _plt()
    out_dir = Path(out_dir)
    written = []
    fig, ax = plt.subplots(figsize=(9, 6.5), constrained_layout=True)
    for cls, (marker, colour) in CLASS_MARKERS.items():
        for converged in (True, False):
            pts = [p for p in points if p.best_class == cls and p.converged == converged]
            if pts:
                ax.scatter([p.v_imp for p in pts], [p.theta_imp for p in pts], marker=marker, s=110,
                           color=colour if converged else "none", edgecolors=colour if not converged else "k",
                           linewidths=1.5, label=f"{cls}" + ("" if converged else " (not converged)"))
    missing = [p for p in points if not p.classes]
    if missing:
        ax.scatter([p.v_imp for p in missing], [p.theta_imp for p in missing], marker="x",
                   color="0.5", s=60, label="not run yet")
    _hit_and_run_boundary(ax, points)
    _study_curves(ax, v_esc)
    _grid_axes(ax, points, v_esc)
    n_conv = sum(p.converged for p in points)
    ax.set_title(f"shape class at the finest N run ({n_conv} of {len(points)} converged)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    written.append(_save(fig, plt, out_dir / "class_map.png", pdf))

    fig, ax = plt.subplots(figsize=(9, 6.5), constrained_layout=True)
    rungs = {n: i for i, n in enumerate(ladder)}
    run_pts = [p for p in points if p.classes]
    if run_pts:
        sc = ax.scatter([p.v_imp for p in run_pts], [p.theta_imp for p in run_pts],
                        c=[rungs.get(p.finest_n, 0) for p in run_pts], cmap="viridis", s=150,
                        vmin=0, vmax=max(len(ladder) - 1, 1),
                        marker="s", edgecolors=["k" if p.converged else "r" for p in run_pts],
                        linewidths=[0.8 if p.converged else 2.5 for p in run_pts])
        bar = fig.colorbar(sc, ax=ax, ticks=list(range(len(ladder))), label="finest N run")
        bar.ax.set_yticklabels([str(n) for n in ladder])
        changed = [p for p in run_pts if len(set(p.classes.values())) > 1]
        ax.scatter([p.v_imp for p in changed], [p.theta_imp for p in changed], marker=".",
                   color="w", s=30, label="class changed with N")
    ax.scatter([], [], marker="s", facecolors="none", edgecolors="r", linewidths=2.5,
               label="not converged")
    if missing:
        ax.scatter([p.v_imp for p in missing], [p.theta_imp for p in missing], marker="x",
                   color="0.5", s=60, label="not run yet")
    _study_curves(ax, v_esc)
    _grid_axes(ax, points, v_esc)
    ax.set_title("convergence of the class over resolution")
    # below the axes, so that the colour bar sits beside them
    fig.legend(fontsize=8, loc="outside lower center", ncol=3)
    written.append(_save(fig, plt, out_dir / "convergence.png", pdf))

    best = [dict(p.outcomes[p.finest_n], v_imp=p.v_imp, theta_imp=p.theta_imp, status="done",
                 shape_class=p.best_class) for p in run_pts]
    written.append(outcome_maps(best, out_dir / "maps.png", v_esc,
                                title="outcome at each point's finest N", pdf=pdf))
    if observed_stats is not None:
        written.append(comparison_figure(best, observed_stats, list(lightcurve_rows),
                                         out_dir / "compare.png", pdf=pdf))
    return written


def speed_figure(dists, out_path, v_esc: float | None = None, atlas_v_imp=(37.5, 412.5),
                 pdf: bool = False) -> Path:
    """Collision-weighted impact-speed distributions (``pyexp.velocities.SpeedDistribution``),
    one curve each, on a logarithmic speed axis, with the speeds the atlas covers shaded (its
    v_imp range, brought back to the speed far away, sqrt(v_imp^2 - v_esc^2), when ``v_esc``
    is given)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    lo, hi = atlas_v_imp
    if v_esc:
        lo, hi = (math.sqrt(max(v * v - v_esc * v_esc, 0.0)) for v in (lo, hi))
    ax.axvspan(max(lo, 1.0), hi, color="tab:green", alpha=0.2,
               label=f"the atlas's range (U {lo:.0f}-{hi:.0f} m/s)")
    for d in dists:
        mid = 0.5 * (d.edges[1:] + d.edges[:-1])
        keep = d.density > 0
        # density per log speed, dP / d ln U = U dP/dU: the area under the curve is the probability
        ax.plot(mid[keep], (mid * d.density)[keep], lw=1.8,
                label=f"{d.label}: mean {d.mean / 1e3:.2f} km/s, P(U < {hi:.0f} m/s) = "
                      f"{d.probability_below(hi):.2g}")
    ax.set_xscale("log")
    ax.set_xlabel("impact speed far from the bodies, U (m/s)")
    ax.set_ylabel("dP / d ln U (collision-weighted)")
    ax.legend(fontsize=8)
    ax.set_title("mutual impact speeds (orbit pairs averaged over their precession angles)")
    return _save(fig, plt, out_path, pdf)


def odds_figure(odds_list, out_path, pdf: bool = False) -> Path:
    """Bars of the probability of each shape class and of each part the atlas does not cover,
    one group of bars per population (``pyexp.odds.Odds``)."""
    from .odds import UNCOVERED  # noqa: PLC0415

    plt = _plt()
    classes = [c for c in CLASS_MARKERS if any(c in o.probabilities for o in odds_list)]
    parts = classes + [u for u in UNCOVERED if any(o.probabilities.get(u, 0) > 0 for o in odds_list)]
    fig, ax = plt.subplots(figsize=(10, 5), constrained_layout=True)
    width = 0.8 / max(len(odds_list), 1)
    x = np.arange(len(parts))
    for k, o in enumerate(odds_list):
        values = [o.probabilities.get(p, 0.0) for p in parts]
        bars = ax.bar(x + (k - (len(odds_list) - 1) / 2) * width, values, width,
                      label=f"{o.label} (mean {o.mean_speed / 1e3:.2f} km/s)")
        for b, v in zip(bars, values):
            if v > 0:
                ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.2g}", ha="center", va="bottom",
                        fontsize=7)
    ax.set_xticks(x, parts, rotation=30, ha="right")
    ax.set_yscale("log")
    smallest = min([v for o in odds_list for v in o.probabilities.values() if v > 0] or [1e-6])
    ax.set_ylim(smallest / 3, 2)
    ax.set_ylabel("probability per collision")
    ax.legend(fontsize=8)
    ax.set_title("odds of each shape class (equal-mass collisions; uncovered parts in grey text)")
    for label in ax.get_xticklabels():
        if label.get_text() in UNCOVERED:
            label.set_color("0.45")
    return _save(fig, plt, out_path, pdf)


def _save(fig, plt, out_path, pdf):
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    if pdf:
        fig.savefig(out_path.with_suffix(".pdf"))
    plt.close(fig)
    return out_path
