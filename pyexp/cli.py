"""The ``pyexp`` command line (DESIGN.md, "Stable interfaces").

    pyexp run [CONFIG.toml] [--v-imp V --theta T --n N --t-end T --seed S --friction-angle F]
              [--set section.key=value ...] [--workspace DIR] [--threads K] [--quiet]
    pyexp catalog list | show RUN | query "SQL" | export FILE.csv|FILE.json | rebuild
    pyexp catalog archive DIR | restore DIR    (run records: finished runs outlive the workspace)
    pyexp sweep [--v-imp V1,V2 --theta T1,T2 --n N1,N2 ...] [--engine local|dask] [--workers K]
    pyexp analyse RUN            recompute a run's outcomes from its snapshots
    pyexp plot map | compare | resolution | snapshot | sequence [...]
    pyexp observed build | stats
    pyexp qstar --v-imp V [--theta T --n-target N]    Q*_D by a sweep over the impactor mass
    pyexp atlas run | status [--ladder N1,N2,...]     the grid at several resolutions, refined
    pyexp velocities --synthetic e=0.15,i=0.13 | --orbits MPCORB.DAT    mutual impact speeds
    pyexp odds [--synthetic e=..,i=.. ...] [--atlas CSV]    the odds of each shape class
    pyexp demo | verify | bench

Exit status: 0 success; 1 a run failed (or a verification problem missed its bound); 2 bad input
(nothing computed, the catalogue untouched); 3 a run was interrupted (checkpointed; run the same
command again to resume).

Each command is argument parsing and one call into the library (pyexp.simulation, sweep,
catalogue, observed, plots, verification, bench); what it prints is the library's result.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import signal
import sys
from pathlib import Path

__all__ = ["main"]

#: pyexp.observed.DEFAULT_LCDB (spelled out so that `pyexp --help` imports nothing heavy;
#: tests/test_layers.py checks they agree)
_DEFAULT_LCDB = Path("..") / "shared" / "data" / "asteroid-shapes" / "lcdb" / "lcdb_fd_basic_2020Mar25.csv"


def _workspace(args) -> Path:
    from .rundir import workspace_path

    return workspace_path(args.workspace)


def _threads(args):
    if args.threads is not None:
        from . import sph

        sph.set_threads(args.threads)


def _verify(args, slow=False, label="verification") -> int:
    from . import sph, verification

    only = getattr(args, "only", None)
    unknown = [name for name in only or [] if name not in verification.PROBLEMS]
    if unknown:
        print(f"pyexp {label}: no verification problem {', '.join(map(repr, unknown))}; the "
              f"problems are: {', '.join(verification.PROBLEMS)}", file=sys.stderr)
        return 2
    _threads(args)
    max_threads, team = sph.thread_report()
    print(f"pyexp {label}: physics verification problems (SI units), {team} OpenMP threads")
    results = verification.run_all(names=only, slow=slow)
    markdown = verification.write_report(results, _workspace(args) / label)
    failed = [k for k, v in results.items() if not v["passed"]]
    print(f"figures written to {(markdown.parent / 'verification.json').resolve()}; "
          f"report: {markdown.resolve()}")
    if failed:
        print(f"FAILED: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


#: the demo's collision: the study's default impact at a resolution and end time that finish in
#: a few minutes on 2 cores (the study: 1e5 particles to 1e5 s)
DEMO_N_TOTAL = 3000
DEMO_T_END = 2.0e4


def _pyexp_command() -> str:
    """How the user's shell reaches this pyexp, for the hints printed: ``pyexp`` where it is
    installed outside a virtual environment or that environment is activated; else the path of
    the environment's script (relative to the working folder when inside it: ``.venv/bin/pyexp``
    after `make demo`, which runs it without activating anything)."""
    import shutil

    script = Path(sys.executable).parent / "pyexp"
    in_venv = sys.prefix != sys.base_prefix
    active = os.environ.get("VIRTUAL_ENV")
    if not script.is_file():
        return "pyexp" if shutil.which("pyexp") else f"{sys.executable} -m pyexp"
    if not in_venv or (active and Path(active).resolve() == Path(sys.prefix).resolve()):
        return "pyexp"
    try:
        return str(script.absolute().relative_to(Path.cwd()))
    except ValueError:
        return str(script.absolute())


def cmd_demo(args) -> int:
    from . import config as cfg
    from . import ic, plots, rundir, simulation

    _threads(args)
    # the output schedule of `pyexp run` (10 snapshots): the demo's run is the same run as
    # `pyexp run --n 3000 --t-end 2e4`, and either finds the other's result
    conf = cfg.apply_overrides(cfg.RunConfig(), {"impact.n_total": args.n or DEMO_N_TOTAL,
                                                 "output.t_end": args.t_end or DEMO_T_END})
    try:
        simulation.validate(conf)
        workspace = _workspace(args)
        rundir.check_workspace(workspace)
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    imp = conf.impact
    derived = ic.two_body_derived(imp.radius, cfg.material_of(imp))
    print(f"pyexp demo: a collision of two {imp.radius / 1e3:g} km basalt bodies at v_imp = "
          f"{imp.v_imp:g} m/s (v_imp/v_esc = {imp.v_imp / derived['v_esc_m_s']:.2f}), theta_imp = "
          f"{imp.theta_imp:g} deg, {imp.n_total} particles, to t = {conf.output.t_end:g} s "
          f"({conf.output.t_end / derived['t_acc_s']:.0f} t_acc)")
    result = _run(conf, workspace, progress=not args.quiet)
    if isinstance(result, int):
        return result
    _print_result(result, workspace)
    if result.status != "done":
        return 1 if result.status == "failed" else 3
    snapshots = rundir.RunDirectory(result.run_dir).snapshots()
    if not snapshots:           # a run restored from its record (pyexp.archive) has none
        print(f"  run {result.run_id} has no snapshots here (restored from its record): "
              "no picture of its largest remnant")
        return 0
    last = snapshots[-1]
    png = result.run_dir / "largest_remnant.png"
    plots.remnant_figure(last, png, derived["m_target_kg"],
                         title=f"v_imp = {imp.v_imp:g} m/s, theta_imp = {imp.theta_imp:g} deg, "
                               f"N = {imp.n_total}")
    snaps = result.run_dir / "snapshots"
    print(f"  picture of the largest remnant: {png.resolve()}")
    print(f"  snapshots (HDF5, SWIFT format: swiftsimio, yt, pynbody; ParaView: open the .xdmf files): {snaps.resolve()}")
    print(f"  conserved quantities per chunk: {(result.run_dir / 'conserved.csv').resolve()}")
    pyexp = _pyexp_command()
    ws = f" --workspace {args.workspace}" if args.workspace else ""
    print(f"  look further: {pyexp} catalog list{ws}; {pyexp} catalog show {result.run_id[:8]}{ws}; "
          f"h5py.File('{last}')")
    activate = Path(pyexp).parent / "activate"
    if pyexp != "pyexp" and activate.is_file():
        print(f"  (or `source {activate}` first: then `pyexp` is that command)")
    return 0


def cmd_verify(args) -> int:
    return _verify(args, slow=True, label="verify")


class _VerifyHelp(argparse.Action):
    """-h/--help of ``pyexp verify``: the usual help, then every problem of
    ``verification.PROBLEMS`` by name (the module imported only when the help is asked for)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from . import verification

        width = max(map(len, verification.PROBLEMS))
        parser.epilog = "problems (* the slow ones; `pyexp verify` runs them all):\n" + "\n".join(
            f"  {name:<{width}} {'*' if problem.slow else ' '} {problem.description}"
            for name, problem in verification.PROBLEMS.items())
        parser.print_help()
        parser.exit()


def cmd_bench(args) -> int:
    from . import bench

    _positive = [("n", args.n), ("threads", args.threads), ("repeats", [args.repeats]),
                 ("rounds", [args.rounds]), ("pairs", [args.pairs])]
    for name, values in _positive:
        for v in values or []:
            if v < 1:
                print(f"pyexp bench: --{name} {v} must be >= 1", file=sys.stderr)
                return 2
    if args.ab:
        return _bench_ab(args, bench)
    if args.efficiency:
        ns = args.n or [100_000]
        small = [n for n in ns if n < 100]
        if small:
            print(f"pyexp bench --efficiency: --n {small[0]} is too small to benchmark (>= 100)",
                  file=sys.stderr)
            return 2
        threads = sorted(set(args.threads or [1, 2]))
        if len(threads) != 2:
            print(f"pyexp bench --efficiency: --threads {threads} must name two thread counts",
                  file=sys.stderr)
            return 2
        for n in ns:
            if not args.json:
                print(f"N = {n}: {threads[0]} against {threads[1]} threads, {args.pairs} pairs "
                      "of blocks in one process")
            r = bench.paired_efficiency(n, tuple(threads), pairs=args.pairs,
                                        echo=None if args.json else print)
            if args.json:
                print(json.dumps(r))
            else:
                given = r["efficiency_on_cpus_given"]
                print(f"parallel efficiency at N = {r['n']}, median of {r['pairs']} pairs: "
                      f"{100 * r['efficiency']:.0f} % wall clock (mean "
                      f"{100 * r['efficiency_mean']:.0f} %, pairs "
                      f"{100 * min(r['pair_efficiencies']):.0f}-"
                      f"{100 * max(r['pair_efficiencies']):.0f} %)"
                      + (f", {100 * given:.0f} % on the CPU time the host gave"
                         if given is not None else ""))
        return 0
    ns = args.n or [20_000, 100_000]
    threads = args.threads or [1, 2]
    bench.main_table(ns, threads, as_json=args.json, repeats=args.repeats, rounds=args.rounds)
    return 0


def _bench_ab(args, bench) -> int:
    import shutil

    other = shutil.which(args.ab) or args.ab
    if not Path(other).is_file():
        return _fail_input(f"--ab {args.ab}: no such Python (give the interpreter of the other "
                           "build's environment, e.g. /tmp/b44f1a5/venv/bin/python)")
    n, threads = (args.n or [100_000])[0], (args.threads or [2])[0]
    if not args.json:
        print(f"N = {n}, {threads} threads: this build (A, {sys.executable}) against {other} (B), "
              f"{args.pairs} pairs of processes, alternating")
    r = bench.ab_compare(other, n=n, threads=threads, pairs=args.pairs,
                         echo=None if args.json else print)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"A = {r['code_a']}, B = {r['code_b']}: A/B particle-steps per second "
              f"{r['ratio_median']:.3f} (median; pairs {r['ratio_min']:.3f}-{r['ratio_max']:.3f}), "
              f"simulated s per wall s {r['sim_ratio_median']:.3f} "
              f"({r['sim_ratio_min']:.3f}-{r['sim_ratio_max']:.3f})")
    return 0


def _fail_input(message: str) -> int:
    print(f"pyexp: error: {message}", file=sys.stderr)
    return 2


def _check_output(flag: str, path, folder: bool = False) -> None:
    """ConfigError naming ``flag`` and ``path`` where the output cannot be written there, checked
    before any compute: a file's path that is a folder, a folder's path that is a file, or a
    path below a file or below a folder this process may not write in (folders still missing
    are made when the output is written)."""
    from .config import ConfigError

    if not path:                 # not given (an empty --out means the default too)
        return
    p = Path(path)
    if folder and p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {path}: is a file, not a folder")
    if not folder and p.is_dir():
        raise ConfigError(f"{flag} {path}: is a folder, not a file")
    probe = p if folder else p.parent
    while not probe.exists() and probe != probe.parent:      # the nearest existing ancestor
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(f"{flag} {path}: {probe} is a file, so nothing can be written below it")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {path}: the folder {probe} is not writable")


def _records_folder(path) -> None:
    """--records, checked before any compute (the sweep makes the folder before its first run,
    so that a record cannot fail to be written only after a run of hours)."""
    from .config import ConfigError

    if path is None:
        return
    if not str(path).strip():
        raise ConfigError("--records '' needs a folder")
    _check_output("--records", path, folder=True)


def _fail_io(command: str, exc: OSError) -> int:
    """A file that could not be read or written after all (a full disk, a damaged snapshot):
    the message, exit status 1 (what was computed is kept in the workspace)."""
    where = f"{exc.filename}: " if exc.filename else ""
    print(f"pyexp {command}: {where}{exc.strerror or exc}", file=sys.stderr)
    return 1


_FLAG_FIELDS = {"v_imp": "impact.v_imp", "theta": "impact.theta_imp", "n": "impact.n_total",
                "seed": "impact.seed", "friction_angle": "impact.friction_angle",
                "radius": "impact.radius", "material": "impact.material", "t_end": "output.t_end",
                "snapshots": "output.snapshots", "checkpoint_interval": "output.checkpoint_interval",
                "target_radius": "target.radius", "target_material": "target.material",
                "target_spin": "target.spin", "mass_ratio": "impactor.mass_ratio",
                "impactor_radius": "impactor.radius", "impactor_material": "impactor.material",
                "impactor_friction_angle": "impactor.friction_angle",
                "impactor_spin": "impactor.spin"}
#: flags whose value is a vector written "x,y,z"
_VECTOR_FLAGS = ("target_spin", "impactor_spin")
#: flags of fields whose 0 (or -1) means "not set" in a configuration: given on the command
#: line, such a value is refused rather than silently meaning "as the target / [impact]"
_POSITIVE_FLAGS = ("target_radius", "mass_ratio", "impactor_radius", "impactor_friction_angle")


def _vector(text: str):
    """"x,y,z" as a list of floats, or the text itself (which the configuration then refuses,
    naming the field)."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        return text


def _config_from_args(args):
    from . import config as cfg

    conf = cfg.load(args.config) if args.config else cfg.RunConfig()
    overrides = {}
    for flag, dotted in _FLAG_FIELDS.items():
        value = getattr(args, flag, None)
        if value is None:
            continue
        if flag in _POSITIVE_FLAGS and not value > 0:     # 0 / -1 mean "not set" in a file
            raise cfg.ConfigError(f"{dotted} = {value!r} must be > 0 (--{flag.replace('_', '-')}; "
                                  "0 and -1 mean 'not set' only in a configuration file)")
        overrides[dotted] = _vector(value) if flag in _VECTOR_FLAGS else value
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise cfg.ConfigError(f"--set {item!r} must be section.key=value")
        overrides[key.strip()] = value.strip()
    return cfg.apply_overrides(conf, overrides) if overrides else conf


def cmd_run(args) -> int:
    from . import config as cfg
    from . import rundir, simulation

    try:
        conf = _config_from_args(args)
        if args.threads is not None and args.threads < 1:
            raise cfg.ConfigError(f"--threads {args.threads} must be >= 1")
        simulation.validate(conf)
        workspace = _workspace(args)
        rundir.check_workspace(workspace)
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    result = _run(conf, workspace, threads=args.threads, progress=not args.quiet,
                  allow_code_change=args.allow_code_change)
    if isinstance(result, int):
        return result
    _print_result(result, workspace)
    return {"done": 0, "failed": 1, "interrupted": 3}.get(result.status, 1)


def _run(conf, workspace, **options):
    """``simulation.run``, or the exit status of a refusal: 2 for what is refused before any
    compute (CodeChanged, ScheduleChanged, a damaged or locked catalogue), 1 for a run that
    another process is computing."""
    from . import config as cfg
    from . import simulation

    try:
        return simulation.run(conf, workspace, **options)
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    except simulation.RunBusy as exc:
        print(f"pyexp: {exc}", file=sys.stderr)
        return 1


def _print_result(result, workspace):
    print(f"run {result.run_id}: {result.status}"
          + ("" if result.recomputed else " (already done, not recomputed)")
          + f", t = {result.t:.6g} s, {result.steps} steps, {result.wall_seconds:.1f} s wall")
    if result.error:
        print(f"  {result.error}")
    if result.outcomes:
        o = result.outcomes[-1]
        print(f"  outcome at t = {o['t']:.6g} s: M_lr/M_target = {o['m_lr_ratio']:.3f}, "
              f"b/a = {o['b_a']:.3f}, c/a = {o['c_a']:.3f}, class {o['shape_class']}")
        extra = []

        def known(key):
            value = o.get(key)
            return isinstance(value, (int, float)) and value == value and abs(value) != float("inf")

        if known("m_lr_total_ratio"):
            extra.append(f"M_lr/M_tot = {o['m_lr_total_ratio']:.3f}")
        if known("m_bound_total_ratio"):
            extra.append(f"bound M/M_tot = {o['m_bound_total_ratio']:.3f}")
        if known("spin_period"):
            extra.append(f"spin period {o['spin_period'] / 3600:.3g} h")
        if o.get("hit_and_run"):
            extra.append("hit-and-run")
        if extra:
            print("  " + ", ".join(extra))
    print(f"  run directory: {result.run_dir.resolve()}")
    print(f"  catalogue: {(workspace / 'catalog.sqlite').resolve()}  ({_pyexp_command()} catalog show "
          f"{result.run_id})")


def _catalogue(args):
    """The workspace's catalogue: read-only for every action but ``rebuild``."""
    from .catalogue import Catalogue

    return Catalogue(_workspace(args) / "catalog.sqlite", readonly=args.action != "rebuild")


_LIST_COLUMNS = ("run_id", "status", "v_imp", "theta_imp", "n_particles", "t_end", "seed",
                 "m_lr_ratio", "b_a", "c_a", "shape_class")


def _table(rows, columns):
    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    cells = [[fmt(r.get(c)) for c in columns] for r in rows]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def _rebuild(args) -> int:
    from .catalogue import Catalogue

    ws = _workspace(args)
    if not ws.is_dir():              # a typo would otherwise make an empty workspace, exit 0
        return _fail_input(f"no workspace {ws}: the folder of the run directories to index "
                           "(--workspace, default $PYEXP_WORKSPACE or ./runs)")
    done = Catalogue.rebuild_at(ws / "catalog.sqlite", ws)
    if done.set_aside:
        print(f"the catalogue was damaged: moved aside to {done.set_aside}")
    print(f"catalogue rebuilt from {done.runs} run directories under {ws.resolve()}")
    for rid in done.interrupted:
        print(f"  {rid}: its process had died: now interrupted (run it again to resume)")
    for line in done.unreadable:
        print(f"  left out, cannot be read: {line} (`pyexp run` of its configuration sets the "
              "damaged file aside and computes the run again)")
    return 0


def _archive(args) -> int:
    """``catalog archive DIR``: the record of every done run of the workspace into DIR."""
    from . import archive

    if not args.arg:
        return _fail_input("catalog archive needs the folder to write the run records to")
    ws = _workspace(args)
    if not ws.is_dir():
        return _fail_input(f"no workspace {ws}")
    _check_output("catalog archive", args.arg, folder=True)
    try:
        done = archive.save(ws, args.arg, replace=args.replace)
    except OSError as exc:
        return _fail_io("catalog archive", exc)
    print(f"run records in {Path(args.arg).resolve()}: {len(done.written)} written, "
          f"{len(done.unchanged)} unchanged; {len(done.unfinished)} runs not done have none")
    if done.differs:
        print(f"  kept {len(done.differs)} records whose run in the workspace differs (computed "
              f"again; --replace writes the workspace's): {', '.join(done.differs)}")
    return 0


def _restore(args) -> int:
    """``catalog restore DIR``: the runs of DIR's records that the workspace lacks, in it
    and in its catalogue (with any done run of those already there that it lacks)."""
    import sqlite3

    from . import archive
    from .catalogue import Catalogue, row_of_record
    from .rundir import check_workspace, done_record

    if not args.arg:
        return _fail_input("catalog restore needs the folder of run records")
    if not Path(args.arg).is_dir():
        return _fail_input(f"no run-record folder {args.arg}")
    ws = _workspace(args)
    check_workspace(ws)
    cat = Catalogue(ws / "catalog.sqlite")

    def catalogue_it(run_dir):
        done = done_record(run_dir)
        if done is not None:
            cat.upsert_run(row_of_record(done[0], run_dir))
            cat.set_outcomes(done[0]["run_id"], done[1])

    try:
        done = archive.restore(args.arg, ws, on_restored=catalogue_it)
        for rid in done.present:        # say, restored by a restore killed before its upsert
            if cat.run(rid) is None:
                catalogue_it(ws / rid)
    except OSError as exc:
        return _fail_io("catalog restore", exc)
    except sqlite3.OperationalError as exc:
        print(f"pyexp catalog restore: {ws / 'catalog.sqlite'}: {exc} (the runs restored are in "
              "the workspace; `pyexp catalog rebuild` catalogues them)", file=sys.stderr)
        return 1
    finally:
        cat.close()
    print(f"{len(done.restored)} runs restored into {ws.resolve()} from "
          f"{Path(args.arg).resolve()} (no snapshots, no checkpoint); "
          f"{len(done.present)} already there, kept as they are")
    for line in done.unreadable:
        print(f"  refused: {line}", file=sys.stderr)
    return 1 if done.unreadable else 0


def cmd_catalog(args) -> int:
    from .catalogue import CatalogueDamaged

    try:
        if args.action in ("list", "rebuild") and args.arg is not None:
            return _fail_input(f"catalog {args.action} takes no argument (given {args.arg!r}); "
                               "`pyexp catalog show RUN_ID` shows one run, `catalog query SQL` "
                               "selects")
        if args.action == "rebuild":
            return _rebuild(args)
        if args.action in ("archive", "restore"):
            return _archive(args) if args.action == "archive" else _restore(args)
        cat = _catalogue(args)
    except (FileNotFoundError, ValueError) as exc:
        return _fail_input(str(exc))
    try:
        return _catalog_action(args, cat)
    except CatalogueDamaged as exc:
        return _fail_input(str(exc))
    finally:
        cat.close()


def _catalog_action(args, cat) -> int:
    """One catalogue action but rebuild, on a read-only catalogue."""
    if args.action == "list":
        if args.stale:
            from . import provenance

            here = provenance.code_source()
            rows = cat.made_by_other_code(here)
            print(f"{len(rows)} runs made by other code than the installed "
                  f"{provenance.code_revision()} (sources {here}); `pyexp sweep ... "
                  "--recompute-stale` over their conditions moves them to "
                  "WORKSPACE/superseded/ and computes them again")
        else:
            rows = cat.final_table()
        columns = _LIST_COLUMNS
        if any(r.get("mass_ratio") not in (None, 1.0) for r in rows):   # unequal bodies listed
            columns = columns[:4] + ("mass_ratio", "q_impact") + columns[4:]
        print(_table(rows, columns + (("code_revision",) if args.stale else ())))
    elif args.action == "show":
        if not args.arg:
            return _fail_input("catalog show needs a run id")
        row = cat.find_run(args.arg)
        if row is None:
            several = len(cat.prefixed(args.arg))
            return _fail_input(f"run id prefix {args.arg!r} is ambiguous in the catalogue "
                               f"({several} runs)" if several else
                               f"no run {args.arg!r} in the catalogue")
        row = {k: v for k, v in row.items() if k != "config_json"}
        print(json.dumps({"run": row, "outcomes": cat.outcomes(row["run_id"])}, indent=1))
    elif args.action == "query":
        if not args.arg:
            return _fail_input("catalog query needs an SQL statement")
        try:
            rows = cat.read_query(args.arg)
        except ValueError as exc:
            return _fail_input(str(exc))
        print(_table(rows, list(rows[0])) if rows else "(no rows)")
    elif args.action == "export":
        if not args.arg:
            return _fail_input("catalog export needs a file name ending in .csv or .json")
        try:
            n = cat.export(args.arg)
        except (ValueError, OSError) as exc:
            return _fail_input(str(exc))
        print(f"{n} runs written to {Path(args.arg).resolve()}")
    return 0


def _list_of(text, kind, flag):
    from . import config as cfg

    what = "integers" if kind is int else "numbers"
    parts = [v.strip() for v in text.split(",")]
    if not any(parts) or (len(parts) > 1 and not all(parts)):   # '' or '100,,200': a slip
        raise cfg.ConfigError(f"--{flag} {text!r} must be a comma-separated list of {what}")
    try:
        return [kind(v) for v in parts]
    except ValueError as exc:
        raise cfg.ConfigError(f"--{flag} {text!r} must be a comma-separated list of {what}") from exc


def cmd_sweep(args) -> int:
    from . import config as cfg
    from . import sweep

    try:
        base = _config_from_args(args)
        configs = sweep.grid(
            base,
            v_imp=_list_of(args.v_imps, float, "v-imp") if args.v_imps is not None else None,
            theta_imp=_list_of(args.thetas, float, "theta") if args.thetas is not None else None,
            n_total=_list_of(args.ns, int, "n") if args.ns is not None else None,
            friction_angle=_list_of(args.frictions, float, "friction-angle") if args.frictions is not None else None,
            seeds=_list_of(args.seeds, int, "seeds") if args.seeds is not None else None)
        workspace = _workspace(args)
        _records_folder(args.records)
        deadline = _deadline(args.deadline_hours)
        report = sweep.sweep(configs, workspace, engine=args.engine, workers=args.workers,
                             threads_per_run=args.threads_per_run, scheduler=args.scheduler,
                             progress=not args.quiet, recompute_stale=args.recompute_stale,
                             allow_code_change=args.allow_code_change, records_dir=args.records,
                             deadline=deadline, costs=(sweep.deadline_costs(configs, workspace)
                                                       if deadline else None))
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    print(f"sweep: {report.total} runs, {report.skipped} already done, {report.computed} computed, "
          f"{len(report.failed)} failed; catalogue {(workspace / 'catalog.sqlite').resolve()}")
    if report.deferred:
        print(f"  {len(report.deferred)} runs not started: they would not have ended within "
              f"--deadline-hours {args.deadline_hours:g} at their estimated cost (the same "
              "command, given time for them, starts them)")
    for rid, where in report.superseded or []:
        print(f"  {rid}: made by other code (or an older set-up); moved to {where}")
    if report.stale_kept:
        print(f"  {len(report.stale_kept)} of the runs already done were made by other code than "
              "the installed one (pyexp catalog list --stale); --recompute-stale computes them again")
    for rid, error in report.failed:
        print(f"  {rid}: {error}")
    return 1 if report.failed else 0


def _shapes_rows(given: str | None):
    """The rows of the observed-shape table (``observed.shapes_table``), or None after saying
    why there are none; the table used is named on stderr, since which one wins depends on
    the folder."""
    from . import observed

    table = observed.shapes_table(given)
    try:
        rows = observed.read_shapes_table(table)
    except FileNotFoundError as exc:
        _fail_input(str(exc))
        return None
    print(f"pyexp: observed-shape table {table}", file=sys.stderr)
    return rows


def _lcdb_or_note(given: str, shape_rows) -> Path | None:
    """The LCDB table if it is there; else None, after saying what the output leaves out."""
    from . import observed

    lcdb = observed.beside_project(given) if Path(given) == _DEFAULT_LCDB else Path(given)
    if lcdb.exists():
        return lcdb
    unsized = observed.unsized_models(shape_rows)
    print(f"pyexp: note: no LCDB table at {lcdb} (--lcdb): the lightcurve constraints are "
          f"left out, and so are the models without a size of their own"
          + (f" ({', '.join(unsized)})" if unsized else ""), file=sys.stderr)
    return None


def _observed_stats(args) -> int:
    from . import observed

    rows = _shapes_rows(args.shapes)
    if rows is None:
        return 2
    lcdb = _lcdb_or_note(args.lcdb, rows)
    print(observed.format_summary(observed.summary(rows, lcdb, args.min_diameter)))
    return 0


def cmd_observed(args) -> int:
    from . import observed

    if args.action == "stats":
        return _observed_stats(args)
    folder = Path(args.source) if args.source else observed.beside_project(observed.DEFAULT_SHAPES_FOLDER)
    if not (folder / "manifest.csv").exists():
        return _fail_input(f"no manifest.csv in {folder} (give --from DIR: a folder of DAMIT "
                           "text models with a manifest)")
    try:
        _check_output("--out", args.out)
    except ValueError as exc:
        return _fail_input(str(exc))
    try:
        n = observed.build_table(folder, args.out)
    except observed.MeshError as exc:
        return _fail_input(str(exc))
    except OSError as exc:
        return _fail_io("observed", exc)
    print(f"{n} shape models measured (inertia and caliper axes, volume-equivalent diameter); "
          f"table written to {Path(args.out).resolve()}")
    return 0


def _plot_run(args) -> int:
    from . import plots, rundir

    if not args.run:
        return _fail_input(f"plot {args.kind} needs --run RUN_ID")
    if args.extent is not None and not (math.isfinite(args.extent) and args.extent > 0):
        return _fail_input(f"--extent {args.extent} must be a positive number of km")
    try:
        _check_output("--out", args.out)
        run_dir = rundir.find_run_dir(args.run, _workspace(args))
    except (FileNotFoundError, ValueError) as exc:
        return _fail_input(str(exc))
    snaps = rundir.RunDirectory(run_dir).snapshots()
    if not snaps:
        try:
            restored = rundir.RunDirectory(run_dir).read_record().get("restored_from")
        except (ValueError, AttributeError):      # a damaged run.json: only the plain message
            restored = None
        return _fail_input(f"run {run_dir.name} has no snapshots" + (
            f" (restored from its record {restored.get('record')}, which keeps no snapshots; "
            f"to draw them, compute it again in another workspace: `pyexp run "
            f"{run_dir / 'config.toml'} --workspace NEW`)" if isinstance(restored, dict) else ""))
    out = _figure_path(args.out or (run_dir / f"{args.kind}_{args.color}_{args.axis}.png"))
    if args.kind == "snapshot":
        try:
            snaps = [_snapshot_numbered(snaps, args.index)]
        except ValueError as exc:
            return _fail_input(str(exc))
    if unreadable := [p for p in snaps if not _is_hdf5(p)]:
        return _fail_io("plot", OSError(f"snapshot {unreadable[0]} cannot be read (not HDF5, or "
                                        f"cut short){f' (and {len(unreadable) - 1} more)' if len(unreadable) > 1 else ''}"))
    try:
        if args.kind == "snapshot":
            plots.snapshot_figure(snaps[0], out, args.color, args.axis, pdf=args.pdf)
        else:
            plots.sequence_figure(snaps, out, args.color, args.axis, pdf=args.pdf,
                                  extent_km=args.extent)
    except ValueError as exc:
        return _fail_input(str(exc))
    except OSError as exc:
        return _fail_io("plot", exc)
    print(f"figure written to {out.resolve()}")
    return 0


def _snapshot_numbered(snaps, index):
    """The snapshot of --index: its number N (snap_NNNN.hdf5), not its place among the files
    there (one may be missing); None is the last, and -1, -2 ... count from the last."""
    numbers = {int(m.group(1)): p for p in snaps if (m := re.fullmatch(r"snap_(\d+)", p.stem))}
    ordered = [numbers[k] for k in sorted(numbers)] or snaps     # a stray name is not counted
    if index is None:
        return ordered[-1]
    picked = (ordered[index] if -len(ordered) <= index else None) if index < 0 else numbers.get(index)
    if picked is None:
        raise ValueError(f"--index {index}: the run has no such snapshot (it has numbers "
                         f"{_ranges(sorted(numbers))})")
    return picked


def _figure_path(path) -> Path:
    """An --out without a suffix gets .png, which is what matplotlib writes then (so that the
    path printed is the file's)."""
    path = Path(path)
    return path if path.suffix else path.with_suffix(".png")


def _ranges(numbers) -> str:
    """0, 1, 2, 4, 5 -> '0-2, 4-5'."""
    spans, start = [], None
    for k, n in enumerate(numbers):
        if start is None:
            start = n
        if k + 1 == len(numbers) or numbers[k + 1] != n + 1:
            spans.append(f"{start}" if start == n else f"{start}-{n}")
            start = None
    return ", ".join(spans) or "none"


def _is_hdf5(path) -> bool:
    import h5py

    try:
        return bool(h5py.is_hdf5(path))
    except OSError:
        return False


def _plot_catalogue(args, rows, out) -> int:
    from . import ic, observed, plots

    if args.kind == "map":
        # the mutual escape speed the run recorded (unequal bodies), else the equal bodies'
        v_esc = rows[0].get("v_esc") or ic.two_body_derived(rows[0]["radius"] or 50e3)["v_esc_m_s"]
        plots.outcome_maps(rows, out, v_esc, pdf=args.pdf)
    elif args.kind == "resolution":
        conditions = {(r["v_imp"], r["theta_imp"]) for r in rows}
        if len(conditions) != 1:
            return _fail_input(f"plot resolution needs runs of one impact condition (use --where); "
                               f"the selection has {len(conditions)}")
        try:
            plots.resolution_figure(rows, out, pdf=args.pdf)
        except ValueError as exc:
            return _fail_input(str(exc))
    else:
        table = _shapes_rows(args.shapes)
        if table is None:
            return 2
        lcdb = _lcdb_or_note(args.lcdb, table)
        sizes = observed.lcdb_diameters(lcdb) if lcdb else None
        stats = observed.shape_statistics(table, fallback_diameters=sizes)
        lc = observed.lightcurve_constraints(lcdb) if lcdb else []
        plots.comparison_figure(rows, stats, lc, out, pdf=args.pdf)
    print(f"figure written to {out.resolve()}")
    return 0


def cmd_plot(args) -> int:
    from .catalogue import Catalogue

    if args.kind in ("snapshot", "sequence"):
        return _plot_run(args)
    try:
        _check_output("--out", args.out)
        cat = Catalogue(_workspace(args) / "catalog.sqlite", readonly=True)
    except (FileNotFoundError, ValueError) as exc:
        return _fail_input(str(exc))
    try:
        rows = cat.final_rows(args.where, n_particles=args.n, friction_angle=args.friction_angle,
                              seed=args.seed)
    except ValueError as exc:
        return _fail_input(str(exc))
    finally:
        cat.close()
    if not rows:
        return _fail_input("no runs selected")
    try:
        return _plot_catalogue(args, rows, _figure_path(args.out or (_workspace(args) / f"{args.kind}.png")))
    except OSError as exc:
        return _fail_io("plot", exc)


def cmd_analyse(args) -> int:
    from . import simulation

    try:
        outcomes = simulation.analyse(args.run, _workspace(args))
    except (FileNotFoundError, ValueError) as exc:
        return _fail_input(str(exc))
    for o in outcomes:
        print(f"t = {o['t']:.6g} s: M_lr/M_target = {o['m_lr_ratio']:.3f}, b/a = {o['b_a']:.3f}, "
              f"c/a = {o['c_a']:.3f}, class {o['shape_class']}")
    return 0


def cmd_qstar(args) -> int:
    from . import config as cfg
    from . import qstar, rundir

    try:
        if args.threads is not None and args.threads < 1:
            raise cfg.ConfigError(f"--threads {args.threads} must be >= 1")
        base = _config_from_args(args)
        _check_output("--out", args.out)
        workspace = _workspace(args)
        rundir.check_workspace(workspace)
        qstar.check_arguments(base, args.v_imp, args.theta, args.n_target, args.q_guess,
                              args.step, args.tolerance, args.max_runs)
        print(f"pyexp qstar: Q*_D at v_imp = {args.v_imp:g} m/s, theta = {args.theta:g} deg, "
              f"target resolved by {args.n_target} particles; workspace {workspace}")
        out = Path(args.out) if args.out else workspace / (
            f"qstar-v{args.v_imp:g}-theta{args.theta:g}-n{args.n_target}.json")
        result = qstar.qstar(base, args.v_imp, args.theta, args.n_target, workspace,
                             q_guess=args.q_guess, step=args.step, tolerance=args.tolerance,
                             max_runs=args.max_runs, threads=args.threads,
                             progress=not args.quiet, allow_code_change=args.allow_code_change,
                             on_run=lambda so_far: qstar.write_result(so_far, out))
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    except RuntimeError as exc:
        print(f"pyexp qstar: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:         # the search's JSON, written after every run (its runs are kept)
        return _fail_io("qstar", exc)
    try:
        qstar.write_result(result, out)
    except OSError as exc:
        return _fail_io("qstar", exc)
    if result.bracketed:
        print(f"Q*_D = {result.q_star:.4g} J/kg (bracket {result.q_star_low:.4g} - "
              f"{result.q_star_high:.4g} J/kg), Q*_RD = {result.q_star_reduced:.4g} J/kg, at "
              f"m_i/m_t = {result.mass_ratio_at_threshold:.4g}, from {len(result.runs)} runs")
    else:
        print(f"Q*_D not found: {result.note}")
    print(f"  written: {out}")
    return 0 if result.bracketed else 1


def _atlas_grid(args):
    from . import atlas

    v_imps = _list_of(args.v_imps, float, "v-imp") if args.v_imps is not None else atlas.STUDY_V_IMPS
    thetas = _list_of(args.thetas, float, "theta") if args.thetas is not None else atlas.STUDY_THETAS
    ladder = tuple(_list_of(args.ladder, int, "ladder")) if args.ladder is not None else atlas.LADDER
    from . import config as cfg

    if len(ladder) < 2 or any(b <= a for a, b in zip(ladder, ladder[1:])) or ladder[0] < 1:
        raise cfg.ConfigError(f"--ladder {args.ladder!r} must be two or more increasing particle "
                              "numbers, e.g. 2000,4000,8000,16000")
    if args.max_n is not None and args.max_n < ladder[1]:
        raise cfg.ConfigError(f"--max-n {args.max_n} is below the ladder's second rung {ladder[1]}")
    for flag, out, suffix in (("--csv", args.csv, ".csv"), ("--json", args.json, ".json"),
                              ("--markdown", args.markdown, ".md")):
        if out and not out.lower().endswith(suffix):
            raise cfg.ConfigError(f"{flag} {out!r} must end in {suffix}")
        _check_output(flag, out)
    _check_output("--figures", args.figures, folder=True)
    _records_folder(args.records)
    _deadline(args.deadline_hours)                       # checked here, before any compute
    if args.budget_hours is not None and not args.budget_hours > 0:
        raise cfg.ConfigError(f"--budget-hours {args.budget_hours} must be > 0")
    return v_imps, thetas, ladder


def _deadline(hours: float | None) -> float | None:
    """The time.time() of --deadline-hours from now (None without it), or a ConfigError."""
    import time

    if hours is None:
        return None
    if not (math.isfinite(hours) and hours > 0):
        from . import config as cfg

        raise cfg.ConfigError(f"--deadline-hours {hours} must be > 0")
    return time.time() + hours * 3600


def _print_atlas(points, ladder) -> None:
    # as wide as the longest class name ("super-catastrophic"), so that none is cut
    print("v_imp  theta  " + "  ".join(f"{n:>18d}" for n in ladder) + "  converged  reason")
    for p in points:
        cells = "  ".join(f"{(p.classes.get(n) or '-'):>18s}" for n in ladder)
        print(f"{p.v_imp:5g}  {p.theta_imp:5g}  {cells}  {'yes' if p.converged else 'no ':>9s}  "
              f"{p.reason}")
    done = sum(p.converged for p in points)
    print(f"{done} of {len(points)} points converged; "
          f"{sum(p.next_n is not None for p in points)} need another run")
    from . import atlas

    for n, (count, seconds) in atlas.remaining_estimate(points, ladder).items():
        cost = f"~{seconds / 3600:.1f} h of one thread" if seconds is not None else "cost unknown"
        print(f"  to run at N = {n}: {count} ({cost}, from the finished runs' wall times)")


def cmd_atlas(args) -> int:
    from . import atlas, plots, rundir
    from . import config as cfg
    from .catalogue import Catalogue

    try:
        base = _config_from_args(args)
        v_imps, thetas, ladder = _atlas_grid(args)
        workspace = _workspace(args)
        if args.action == "run":          # status only reads: it makes no folder, writes nothing
            rundir.check_workspace(workspace)
            deferred: set = set()
            points = atlas.run(base, workspace, v_imps, thetas, ladder, args.max_n,
                               args.budget_hours * 3600 if args.budget_hours else None,
                               args.workers, args.threads_per_run, not args.quiet,
                               args.allow_code_change, records_dir=args.records,
                               deadline=_deadline(args.deadline_hours), deferred=deferred)
            if deferred:
                print(f"{len(deferred)} runs not started: they would not have ended within "
                      f"--deadline-hours {args.deadline_hours:g} at their estimated cost (a "
                      "later call with time for them starts them)")
        else:
            path = workspace / "catalog.sqlite"
            if not path.exists():
                raise cfg.ConfigError(f"no catalogue in workspace {workspace} (run `pyexp atlas run` first)")
            cat = Catalogue(path, readonly=True)
            try:
                rows = cat.final_table()
            finally:
                cat.close()
            points = atlas.status(base, rows, v_imps, thetas, ladder, args.max_n,
                                  args.budget_hours * 3600 if args.budget_hours else None, workspace)
    except cfg.ConfigError as exc:
        return _fail_input(str(exc))
    except RuntimeError as exc:
        print(f"pyexp atlas: {exc}", file=sys.stderr)
        return 1
    _print_atlas(points, ladder)
    v_esc = _atlas_v_esc(base)
    rows = atlas.status_rows(points, ladder, v_esc)
    unwritten = 0
    try:
        for out in (args.csv, args.json, args.markdown):
            if out:
                atlas.write_rows(out, rows, ladder)
                print(f"  written: {out}")
        if args.figures:
            stats, lc = _observed_for_compare()
            for path in plots.atlas_figures(points, args.figures, v_esc, ladder, stats, lc):
                print(f"  written: {path}")
    except OSError as exc:
        unwritten = _fail_io("atlas", exc)       # the failed runs are still named below
    failed = [(p, n, why) for p in points for n, why in p.failed.items()]
    for p, n, why in failed:
        print(f"pyexp atlas: {p.v_imp:g} m/s, {p.theta_imp:g} deg at N = {n} ({p.run_ids[n]}) "
              f"failed: {why}", file=sys.stderr)
    if failed and args.action == "run":
        print(f"pyexp atlas: {len(failed)} run(s) failed (above); "
              + ("the tables are written; " if not unwritten else "")
              + "`pyexp atlas run` again tries them again", file=sys.stderr)
        return 1
    return unwritten


def _observed_for_compare():
    """The observed shape statistics and lightcurve bounds that ``plot compare`` uses by
    default, or (None, []) after saying why there are none."""
    from . import observed

    table = _shapes_rows(None)
    if table is None:
        return None, []
    lcdb = _lcdb_or_note(str(_DEFAULT_LCDB), table)
    sizes = observed.lcdb_diameters(lcdb) if lcdb else None
    stats = observed.shape_statistics(table, fallback_diameters=sizes)
    return stats, (observed.lightcurve_constraints(lcdb) if lcdb else [])


def _atlas_v_esc(base) -> float:
    from . import simulation

    return simulation.pair_derived(base)["v_esc_m_s"]


def _add_atlas(sub) -> None:
    p = sub.add_parser("atlas", help="the grid of impact conditions at a ladder of resolutions, "
                                     "refined where the class moves")
    p.add_argument("action", choices=["run", "status"],
                   help="run: compute (resumes; skips what is done); status: the classes, "
                        "convergence and reasons from the catalogue, computing nothing")
    p.add_argument("config", nargs="?", help="TOML configuration of everything not on the grid")
    p.add_argument("--v-imp", dest="v_imps", help="impact velocities (m/s), comma-separated "
                                                  "(default the study's 50..400 by 25)")
    p.add_argument("--theta", dest="thetas", help="impact angles (deg), comma-separated "
                                                  "(default the study's 5..45 by 5)")
    p.add_argument("--ladder", help="particle numbers, coarsest first (default 2000,4000,8000,16000); "
                                    "every point is run at the first two")
    p.add_argument("--max-n", dest="max_n", type=int, help="run no rung above this N")
    p.add_argument("--budget-hours", dest="budget_hours", type=float,
                   help="start no refinement run once the refinement runs (above the first "
                        "two rungs) have recorded this many wall-clock hours in all, finished "
                        "or not (status: say which points it stopped)")
    p.add_argument("--t-end", dest="t_end", type=float, help="simulated end time of each run (s)")
    p.add_argument("--snapshots", type=int, help="evenly spaced snapshots from t = 0 to t_end (0 or 1: at t_end only)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="any configuration value")
    p.add_argument("--workers", type=int, default=2, help="concurrent runs (default 2)")
    p.add_argument("--threads-per-run", dest="threads_per_run", type=int, default=1,
                   help="OpenMP threads of each run (default 1)")
    p.add_argument("--csv", help="write the per-point table here (.csv)")
    p.add_argument("--json", help="write the per-point table here (.json)")
    p.add_argument("--markdown", help="write the per-point table here (.md)")
    p.add_argument("--figures", help="write the atlas figures into this folder")
    _add_deadline(p, "run: ")
    p.add_argument("--records", help="run: save each finished run's record into this folder "
                                     "as it finishes (`pyexp catalog archive`; commit it, so "
                                     "that the runs outlive the workspace)")
    p.add_argument("--allow-code-change", dest="allow_code_change", action="store_true",
                   help="resume runs whose checkpoints another code revision wrote (recorded)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_atlas)


def _population(args, synthetic: str | None):
    """(a, e, i, label, params) of the population the arguments name: a synthetic one, or the
    orbits of a file after the selection."""
    from . import velocities

    if synthetic is not None:
        rms = velocities.parse_synthetic(synthetic)
        a_range = tuple(_list_of(args.a_range, float, "a-range")) if args.a_range is not None else \
            velocities.DEFAULT_A_RANGE_AU
        if len(a_range) != 2:
            raise ValueError(f"--a-range {args.a_range!r} must be A_MIN,A_MAX (AU)")
        a, e, inc = velocities.synthetic_population(args.n_orbits, rms["e"], rms["i"], a_range,
                                                    args.seed)
        label = f"synthetic e={rms['e']:g}, i={rms['i']:g}"
        return a, e, inc, label, {"synthetic": rms, "n_orbits": args.n_orbits,
                                  "a_range_au": list(a_range), "seed": args.seed}
    from . import orbits

    path = Path(args.orbits)
    kind = args.format or ("sbdb" if path.suffix.lower() == ".csv" else "mpcorb")
    reader = {"sbdb": orbits.read_sbdb_csv, "mpcorb": orbits.read_mpcorb}[kind]
    table = orbits.select(reader(path),
                          min_diameter=args.min_diameter * 1e3 if args.min_diameter else None,
                          albedo=args.albedo, region=args.region)
    if len(table) < 2:
        raise ValueError(f"{path}: {len(table)} orbits left after the selection (region "
                         f"{args.region}, min diameter {args.min_diameter} km): no pairs")
    label = f"{path.stem} ({args.region}{f', D >= {args.min_diameter:g} km' if args.min_diameter else ''})"
    return table.a, table.e, table.i, label, {"orbits": str(path), "format": kind,
                                              "region": args.region,
                                              "min_diameter_km": args.min_diameter,
                                              "albedo": args.albedo, "n_orbits": len(table)}


def _whole_number(text: str) -> int:
    """An integer flag that also takes the form its help writes, e.g. 1e6."""
    try:
        value = float(text)
        if value == int(value):
            return int(value)
    except (ValueError, OverflowError):
        pass
    raise argparse.ArgumentTypeError(f"invalid whole number: {text!r}")


def _check_population_args(args) -> None:
    """Every numeric flag of `velocities` and `odds`, before any compute (ValueError naming it)."""
    from . import velocities  # noqa: PLC0415

    def finite(x):
        return x is not None and math.isfinite(x)

    if args.nodes < 2:
        raise ValueError(f"--nodes {args.nodes}: the Gauss-Legendre rule needs at least 2 points")
    if args.nodes > velocities.MAX_GAUSS_NODES:
        raise ValueError(f"--nodes {args.nodes}: at most {velocities.MAX_GAUSS_NODES} points (the "
                         f"default {velocities.GAUSS_NODES} has converged to 1e-4; the cost per "
                         "pair grows as the square of the points)")
    if args.max_pairs < 1:
        raise ValueError(f"--max-pairs {args.max_pairs} must be >= 1")
    if args.n_orbits < 2:
        raise ValueError(f"--n-orbits {args.n_orbits}: a population needs at least 2 orbits")
    if args.v_esc is not None and not (finite(args.v_esc) and args.v_esc >= 0):
        raise ValueError(f"--v-esc {args.v_esc} m/s must be a finite number >= 0")
    if args.threads is not None and args.threads < 1:
        raise ValueError(f"--threads {args.threads} must be >= 1")
    albedo = getattr(args, "albedo", None)
    if albedo is not None and not (finite(albedo) and 0 < albedo <= 1):
        raise ValueError(f"--albedo {albedo} must be in (0, 1]")
    below = getattr(args, "below", None)
    if below is not None and not (finite(below) and below >= 0):
        raise ValueError(f"--below {below} m/s must be a finite number >= 0")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed} must be >= 0 (numpy's random generator)")
    min_diameter = getattr(args, "min_diameter", None)
    if min_diameter is not None:
        if not (finite(min_diameter) and min_diameter >= 0):
            raise ValueError(f"--min-diameter {min_diameter} km must be a finite number >= 0")
        if getattr(args, "synthetic", None) and not getattr(args, "orbits", None):
            raise ValueError("--min-diameter selects bodies of an orbit file (--orbits); a "
                             "synthetic population has no sizes")


def _read_speeds(path):
    """A distribution written by `pyexp velocities`, or ValueError naming the file."""
    import json

    from . import velocities

    try:
        return velocities.SpeedDistribution.from_dict(json.loads(Path(path).read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"--speeds {path}: not a distribution written by `pyexp velocities` "
                         f"({type(exc).__name__}: {exc})") from None


def _speeds_of(args, synthetic):
    from . import velocities

    a, e, inc, label, params = _population(args, synthetic)
    print(f"{label}: {a.size} orbits", file=sys.stderr)
    return velocities.population_speeds(a, e, inc, max_pairs=args.max_pairs, seed=args.seed,
                                        n_nodes=args.nodes, progress=not args.quiet,
                                        label=label, params=params)


def _slug(text: str) -> str:
    """A file-name part of a label: letters, digits and '.' kept, '=' dropped, runs of others
    one '-'."""
    kept = "".join(c if c.isalnum() or c == "." else "" if c == "=" else "-" for c in text)
    return "-".join(part for part in kept.split("-") if part)[:60]


def cmd_velocities(args) -> int:
    import json

    from . import plots, velocities

    try:
        if (args.synthetic is None) == (args.orbits is None):
            raise ValueError("give one population: --synthetic e=RMS,i=RMS or --orbits FILE")
        _check_population_args(args)
        if args.synthetic is not None:
            velocities.parse_synthetic(args.synthetic)
        _threads(args)
        _check_output("--out", args.out, folder=True)
        dist = _speeds_of(args, args.synthetic)
    except (ValueError, FileNotFoundError) as exc:
        return _fail_input(str(exc))
    out = Path(args.out)
    name = f"speeds-{_slug(dist.label)}"
    paths = {ext: out / f"{name}.{ext}" for ext in ("json", "csv", "png")}
    v_esc = args.v_esc if args.v_esc is not None else _study_v_esc()
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths["json"].write_text(json.dumps(dist.as_dict(), indent=1))
        with paths["csv"].open("w") as f:
            f.write("u_low_m_s,u_high_m_s,density_s_m\n")
            for lo, hi, d in zip(dist.edges[:-1], dist.edges[1:], dist.density):
                f.write(f"{lo:g},{hi:g},{d:.6g}\n")
        plots.speed_figure([dist], paths["png"], v_esc)
    except OSError as exc:
        return _fail_io("velocities", exc)
    info = dist.as_dict()
    print(f"population: {dist.label}")
    print(f"pairs: {dist.n_pairs} ({dist.n_crossing} crossing)")
    median = dist.quantile(0.5)
    print(f"mean impact speed (collision-weighted): {dist.mean / 1e3:.3f} km/s; median "
          + (f"{median / 1e3:.3f} km/s" if math.isfinite(median) else
             f"beyond {dist.edges[-1] / 1e3:g} km/s (the histogram's end)"))
    print(f"P(U < {args.below:g} m/s) = {dist.probability_below(args.below):.3g}")
    print(f"mean intrinsic collision probability over the pairs: "
          f"{info['mean_p_i_km2_yr']:.3g} km^-2 yr^-1 per unit cross-section pi (R1 + R2)^2 "
          f"({info['mean_p_i_bottke_km2_yr']:.3g} in Bottke et al. 1994's convention, rate = "
          "P_i (R1 + R2)^2)")
    if dist.n_degenerate:
        print(f"  note: {dist.n_degenerate} pairs have exactly equal perihelia, aphelia or "
              "inclinations, where the model's P_i is infinite; their values depend on --nodes")
    print(f"  written: {paths['json']}, .csv, .png")
    return 0


def _study_v_esc() -> float:
    from . import ic

    return ic.two_body_derived(50e3)["v_esc_m_s"]


def cmd_odds(args) -> int:
    import json

    from . import odds, plots, velocities

    try:
        _check_population_args(args)
        atlas_path = Path(args.atlas) if args.atlas else _default_atlas()
        atlas = odds.read_atlas(atlas_path)
        dists = [_read_speeds(p) for p in args.speeds or []]
        populations = args.synthetic or ([] if dists else ["e=0.15,i=0.13", "e=0.01,i=0.01"])
        for text in populations:
            velocities.parse_synthetic(text)                    # bad input before any compute
        _threads(args)
        _check_output("--out", args.out, folder=True)
        dists += [_speeds_of(args, text) for text in populations]
    except (ValueError, FileNotFoundError, KeyError) as exc:
        return _fail_input(str(exc))
    v_esc = args.v_esc if args.v_esc is not None else _study_v_esc()
    results = [odds.odds(d, atlas, v_esc) for d in dists]
    print(f"atlas: {atlas_path} ({sum(c is not None for c in atlas.values())} of {len(atlas)} "
          f"points with a class); v_imp = sqrt(U^2 + v_esc^2), v_esc = {v_esc:.1f} m/s, "
          "collisions weighted by the focusing factor 1 + v_esc^2 / U^2; impact angles "
          "dP = sin(2 theta) d theta")
    parts = sorted({k for r in results for k in r.probabilities},
                   key=lambda k: (k in odds.UNCOVERED, k))
    print(f"{'':28s}" + "".join(f"{r.label[:32]:>34s}" for r in results))
    for part in parts:
        print(f"{part:28s}" + "".join(f"{r.probabilities.get(part, 0.0):34.3g}" for r in results))
    print(f"{'covered by the atlas':28s}" + "".join(f"{r.covered:34.3g}" for r in results))
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "odds.json").write_text(json.dumps([r.as_dict() for r in results], indent=1))
        with (out / "odds.csv").open("w") as f:
            f.write("part," + ",".join(f'"{r.label}"' for r in results) + "\n")
            for part in parts:
                # Shortest round-trip repr, not rounded: each column then sums to 1 as the
                # computed probabilities do (6 significant digits lost up to ~4e-6 over a column).
                f.write(f'"{part}",' + ",".join(repr(float(r.probabilities.get(part, 0.0)))
                                                 for r in results) + "\n")
        plots.odds_figure(results, out / "odds.png")
        v_edges = odds.cell_edges(sorted({k[0] for k in atlas}))
        plots.speed_figure(dists, out / "speeds.png", v_esc, (v_edges[0], v_edges[-1]))
    except OSError as exc:
        return _fail_io("odds", exc)
    print(f"  written: {out / 'odds.csv'}, odds.json, odds.png, speeds.png")
    return 0


def _default_atlas() -> Path:
    """The converged atlas's table where it is complete, else the first atlas's (stderr says
    which): from the project folder, or the copy installed with pyexp."""
    from importlib import resources

    from . import odds

    root = Path(__file__).resolve().parent.parent
    for base in (Path.cwd(), root):
        table = base / "analysis" / "atlas" / "atlas.csv"
        if table.exists() and _atlas_complete(table):
            print(f"pyexp odds: the converged atlas {table}", file=sys.stderr)
            return table
    for base in (Path.cwd(), root):
        table = base / "analysis" / "atlas" / "first-atlas-2000" / "atlas.csv"
        if table.exists():
            print(f"pyexp odds: note: the first atlas {table} (2000 particles, unequal bodies, "
                  "early stop: superseded; the converged one is not complete yet)", file=sys.stderr)
            return table
    installed = Path(str(resources.files("pyexp").joinpath("data", "first-atlas-2000", "atlas.csv")))
    print(f"pyexp odds: note: the first atlas, as installed with pyexp ({installed})", file=sys.stderr)
    return installed


def _atlas_complete(table: Path) -> bool:
    """Whether a `pyexp atlas status` table has every point's class at the ladder's first two
    rungs (its two coarsest ``class_N`` columns)."""
    import csv

    with table.open(newline="") as f:
        rows = list(csv.DictReader(f))
    rungs = sorted(int(k[len("class_"):]) for k in (rows[0] if rows else {})
                   if k and k.startswith("class_") and k[len("class_"):].isdigit())
    return bool(rows) and len(rungs) >= 2 and all(
        r.get(f"class_{n}") for r in rows for n in rungs[:2])


def _add_population_args(p, synthetic_help: str) -> None:
    p.add_argument("--synthetic", action="append" if "repeat" in synthetic_help else "store",
                   help=synthetic_help)
    p.add_argument("--n-orbits", dest="n_orbits", type=int, default=2000,
                   help="orbits of a synthetic population (default 2000)")
    p.add_argument("--a-range", dest="a_range", help="semimajor axes of a synthetic population, "
                                                     "A_MIN,A_MAX in AU (default 2.06,3.28)")
    p.add_argument("--seed", type=int, default=0, help="random seed (populations, pair draws)")
    p.add_argument("--max-pairs", dest="max_pairs", type=_whole_number, default=1_000_000,
                   help="pairs drawn at random where there are more (default 1e6)")
    p.add_argument("--nodes", type=int, default=32,
                   help="Gauss-Legendre points per dimension (default 32, at most 1024)")
    p.add_argument("--v-esc", dest="v_esc", type=float,
                   help="mutual escape speed of the colliding bodies (m/s; default the atlas's "
                        "two 50 km basalt bodies, 61 m/s)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_velocities(sub) -> None:
    p = sub.add_parser("velocities", help="mutual impact speeds of a population of orbits")
    _add_population_args(p, "synthetic population: e=RMS,i=RMS (Rayleigh, i in rad), e.g. "
                            "e=0.15,i=0.13 (today's belt) or e=0.01,i=0.01 (primordial)")
    p.add_argument("--orbits", help="orbit file: MPCORB.DAT (Minor Planet Center) or a JPL SBDB "
                                    "query export (.csv)")
    p.add_argument("--format", choices=["mpcorb", "sbdb"], help="file format (default by suffix)")
    p.add_argument("--region", choices=["main-belt", "all"], default="main-belt")
    p.add_argument("--min-diameter", dest="min_diameter", type=float,
                   help="keep bodies of at least this diameter (km; from H where not given)")
    p.add_argument("--albedo", type=float, default=0.081,
                   help="geometric albedo for diameters from H (default 0.081, "
                        "pyexp.orbits.DEFAULT_ALBEDO)")
    p.add_argument("--below", type=float, default=400.0,
                   help="report the probability of impact speeds below this (m/s, default 400)")
    p.add_argument("--out", default="velocities", help="output folder (default ./velocities)")
    p.set_defaults(func=cmd_velocities)


def _add_odds(sub) -> None:
    p = sub.add_parser("odds", help="the odds of each shape class from impact speeds and the atlas")
    _add_population_args(p, "synthetic population e=RMS,i=RMS (repeat for several; default "
                            "e=0.15,i=0.13 and e=0.01,i=0.01)")
    p.add_argument("--speeds", action="append", help="a distribution written by `pyexp "
                                                     "velocities` (.json; repeatable)")
    p.add_argument("--atlas", help="atlas table (`pyexp atlas status --csv`, or a catalogue "
                                   "export); default the converged atlas where complete, else the first")
    p.add_argument("--out", default="odds", help="output folder (default ./odds)")
    p.set_defaults(func=cmd_odds)


def _add_qstar(sub) -> None:
    p = sub.add_parser("qstar", help="the catastrophic disruption threshold Q*_D by a sweep "
                                     "over the impactor mass")
    p.add_argument("config", nargs="?", help="TOML configuration of the target and everything else")
    p.add_argument("--v-imp", dest="v_imp", type=float, required=True, help="impact speed (m/s)")
    p.add_argument("--theta", type=float, default=0.0, help="impact angle (deg, default 0)")
    p.add_argument("--n-target", dest="n_target", type=int, default=4000,
                   help="particles of the target at every mass ratio (default 4000)")
    p.add_argument("--q-guess", dest="q_guess", type=float, default=1.0e5,
                   help="first guess of Q*_D (J/kg, default 1e5)")
    p.add_argument("--step", type=float, default=2.0,
                   help="factor on the mass ratio until bracketed (default 2)")
    p.add_argument("--tolerance", type=float, default=0.25,
                   help="stop when the bracket's mass ratios differ by < 1 + this (default 0.25)")
    p.add_argument("--max-runs", dest="max_runs", type=int, default=8, help="at most this many runs")
    p.add_argument("--radius", type=float, help="target radius (m)")
    p.add_argument("--material", help="target material (basalt, ice)")
    p.add_argument("--friction-angle", dest="friction_angle", type=float,
                   help="friction angle of damaged rock (deg)")
    p.add_argument("--seed", type=int, help="random seed of the initial conditions and flaws")
    p.add_argument("--t-end", dest="t_end", type=float, help="simulated end time of each run (s)")
    p.add_argument("--snapshots", type=int, help="evenly spaced snapshots from t = 0 to t_end (0 or 1: at t_end only)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="any configuration value")
    p.add_argument("--out", help="JSON of the search (default WORKSPACE/qstar-....json)")
    p.add_argument("--allow-code-change", dest="allow_code_change", action="store_true",
                   help="resume runs whose checkpoints another code revision wrote (recorded)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_qstar)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="the main job: one collision end to end (200 m/s, 15 deg)")
    p.add_argument("--workspace", help="output folder (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    p.add_argument("--n", type=int, help=f"particles in total (default {DEMO_N_TOTAL})")
    p.add_argument("--t-end", dest="t_end", type=float, help=f"end time in s (default {DEMO_T_END:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_demo)


def _add_verify(sub) -> None:
    p = sub.add_parser("verify", help="physics verification problems with a report",
                       description="Runs the physics verification problems, every one or those "
                                   "named with --only,\nand writes a report with figures.",
                       formatter_class=argparse.RawDescriptionHelpFormatter, add_help=False)
    p.add_argument("-h", "--help", action=_VerifyHelp,
                   help="show this help and the names of the problems, then exit")
    p.add_argument("--only", action="append", metavar="PROBLEM",
                   help="run only this problem (repeatable), e.g. --only late_phase; the names "
                        "are listed below")
    p.add_argument("--workspace", help="output folder (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    p.set_defaults(func=cmd_verify)


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="run (or resume) one collision")
    p.add_argument("config", nargs="?", help="TOML configuration file (default: the built-in one)")
    p.add_argument("--v-imp", dest="v_imp", type=float, help="impact velocity (m/s)")
    p.add_argument("--theta", type=float, help="impact angle (deg, 0 = head-on)")
    p.add_argument("--n", type=int, help="SPH particles in total")
    p.add_argument("--seed", type=int, help="random seed of the initial conditions and flaws")
    p.add_argument("--friction-angle", dest="friction_angle", type=float,
                   help="friction angle of damaged rock (deg)")
    p.add_argument("--radius", type=float, help="radius of each body (m)")
    p.add_argument("--material", help="material of both bodies: a name of pyexp.config.MATERIALS "
                   "(basalt, ice)")
    _add_body_flags(p)
    p.add_argument("--t-end", dest="t_end", type=float, help="simulated end time (s)")
    p.add_argument("--snapshots", type=int, help="evenly spaced snapshots from t = 0 to t_end (0 or 1: at t_end only)")
    p.add_argument("--checkpoint-interval", dest="checkpoint_interval", type=float,
                   help="wall-clock seconds between checkpoints")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="any configuration value, e.g. numerics.c_cfl=0.3 (repeatable)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--threads", type=int, help="OpenMP threads (default: OMP_NUM_THREADS)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--allow-code-change", dest="allow_code_change", action="store_true",
                   help="resume a checkpoint written by another code revision (recorded in run.json)")
    p.set_defaults(func=cmd_run)


def _add_body_flags(p) -> None:
    """The flags of [target] and [impactor] (pyexp.config.TargetConfig, ImpactorConfig)."""
    p.add_argument("--target-radius", dest="target_radius", type=float, help="target radius (m)")
    p.add_argument("--target-material", dest="target_material", help="target material")
    p.add_argument("--target-spin", dest="target_spin", metavar="WX,WY,WZ",
                   help="target angular velocity (rad/s, impact frame; below breakup); a "
                        "value starting with '-' needs '=': --target-spin=-1e-4,0,0")
    p.add_argument("--mass-ratio", dest="mass_ratio", type=float,
                   help="impactor-to-target mass ratio m_i / m_t in (0, 1] (sets the impactor radius)")
    p.add_argument("--impactor-radius", dest="impactor_radius", type=float, help="impactor radius (m)")
    p.add_argument("--impactor-material", dest="impactor_material", help="impactor material")
    p.add_argument("--impactor-friction-angle", dest="impactor_friction_angle", type=float,
                   help="impactor's friction angle of damaged rock (deg)")
    p.add_argument("--impactor-spin", dest="impactor_spin", metavar="WX,WY,WZ",
                   help="impactor angular velocity (rad/s, impact frame; write "
                        "--impactor-spin=-1e-4,0,0 for a leading '-')")


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="a grid of collisions (local process pool or Dask)")
    p.add_argument("config", nargs="?", help="TOML configuration of everything not swept")
    p.add_argument("--v-imp", dest="v_imps", help="impact velocities (m/s), comma-separated")
    p.add_argument("--theta", dest="thetas", help="impact angles (deg), comma-separated")
    p.add_argument("--n", dest="ns", help="particle numbers, comma-separated")
    p.add_argument("--friction-angle", dest="frictions", help="friction angles (deg), comma-separated")
    p.add_argument("--seeds", help="seeds, comma-separated")
    p.add_argument("--t-end", dest="t_end", type=float, help="simulated end time (s)")
    p.add_argument("--snapshots", type=int, help="evenly spaced snapshots from t = 0 to t_end (0 or 1: at t_end only)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="any configuration value")
    p.add_argument("--engine", choices=["local", "dask"], default="local")
    p.add_argument("--workers", type=int, default=2, help="concurrent runs (default 2)")
    p.add_argument("--threads-per-run", dest="threads_per_run", type=int, default=1,
                   help="OpenMP threads of each run (default 1)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (engine dask)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_deadline(p, "")
    p.add_argument("--records", help="save each finished run's record into this folder as it "
                                     "finishes (`pyexp catalog archive`)")
    p.add_argument("--recompute-stale", dest="recompute_stale", action="store_true",
                   help="compute again the runs made by another code revision (their old "
                        "directories are moved to WORKSPACE/superseded/, not deleted)")
    p.add_argument("--allow-code-change", dest="allow_code_change", action="store_true",
                   help="resume checkpoints written by another code revision")
    p.set_defaults(func=cmd_sweep)


def _add_catalog(sub) -> None:
    p = sub.add_parser("catalog", help="the catalogue of runs")
    p.add_argument("action", choices=["list", "show", "query", "export", "rebuild", "archive",
                                      "restore"],
                   help="archive DIR: a record of each done run (its light files: config, "
                        "status, outcomes, conserved quantities; no snapshots) into DIR, so that "
                        "the runs outlive the workspace; restore DIR: those runs back into the "
                        "workspace and its catalogue, where it lacks them")
    p.add_argument("arg", nargs="?", help="run id (show), SQL (query), file (export) or "
                                          "folder (archive, restore)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.add_argument("--stale", action="store_true",
                   help="list: only the runs made by another code revision than the installed one")
    p.add_argument("--replace", action="store_true",
                   help="archive: write the workspace's run over a record of the same run id "
                        "that differs from it (default: keep the record, and name the run)")
    p.set_defaults(func=cmd_catalog)


def _add_plot(sub) -> None:
    p = sub.add_parser("plot", help="figures from the catalogue")
    p.add_argument("kind", choices=["map", "compare", "resolution", "snapshot", "sequence"],
                   help="map: outcomes over (v_imp, theta); compare: with observed shapes; "
                        "resolution: outcome against N for one condition; snapshot / sequence: "
                        "particles of a run's last (or --index) snapshot / of all its snapshots")
    p.add_argument("--n", type=int, help="only runs with this many particles")
    p.add_argument("--friction-angle", dest="friction_angle", type=float, help="only this friction angle")
    p.add_argument("--seed", type=int, help="only this seed")
    p.add_argument("--run", help="run id or prefix (snapshot, sequence)")
    p.add_argument("--index", type=int, help="snapshot number, N of snap_NNNN.hdf5 (default: "
                                             "the last; -1, -2 ... count from the last)")
    p.add_argument("--color", choices=["body", "damage", "density"], default="damage")
    p.add_argument("--axis", choices=["x", "y", "z"], default="z", help="projection axis")
    p.add_argument("--extent", type=float, help="sequence: half-width of every panel about the "
                                                "centre of mass (km; default: from the particles)")
    p.add_argument("--where", help="SQL condition on the runs table, e.g. \"n_particles = 4000\"")
    p.add_argument("--out", help="output PNG (default WORKSPACE/KIND.png)")
    p.add_argument("--pdf", action="store_true", help="also write a PDF")
    p.add_argument("--shapes", help="observed-shape table (default catalog/observed_shapes.csv "
                                    "if run from the project folder, else the copy installed "
                                    "with pyexp)")
    p.add_argument("--lcdb", default=str(_DEFAULT_LCDB),
                   help="LCDB F-D basic table (CSV)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.set_defaults(func=cmd_plot)


def _add_observed(sub) -> None:
    p = sub.add_parser("observed", help="measure observed asteroid shape models (DAMIT text format)")
    p.add_argument("action", choices=["build", "stats"],
                   help="build: write the derived table; stats: statistics of it and of the LCDB")
    p.add_argument("--shapes", help="table (stats; default as for plot compare)")
    p.add_argument("--lcdb", default=str(_DEFAULT_LCDB),
                   help="LCDB F-D basic table as CSV (stats)")
    p.add_argument("--min-diameter", dest="min_diameter", type=float, default=80.0,
                   help="smallest diameter counted, km (stats; default 80)")
    p.add_argument("--from", dest="source", help="folder of models with manifest.csv "
                   "(default ../shared/data/asteroid-shapes)")
    p.add_argument("--out", default="catalog/observed_shapes.csv",
                   help="output CSV (default catalog/observed_shapes.csv, from the project folder; "
                        "the editable install of `make setup` reads this very file)")
    p.set_defaults(func=cmd_observed)


def _add_analyse(sub) -> None:
    p = sub.add_parser("analyse", help="recompute a run's outcomes from its snapshots")
    p.add_argument("run", help="run id (or a unique prefix)")
    p.add_argument("--workspace", help="workspace (default $PYEXP_WORKSPACE or ./runs)")
    p.set_defaults(func=cmd_analyse)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="throughput figures of the kernels")
    p.add_argument("--n", type=int, action="append", help="particles (repeatable; default 2e4 and 1e5)")
    p.add_argument("--threads", type=int, action="append", help="threads (repeatable; default 1 and 2)")
    p.add_argument("--json", action="store_true", help="one JSON object per (n, threads)")
    p.add_argument("--repeats", type=int, default=3,
                   help="timed repetitions per point, the median reported (default 3)")
    p.add_argument("--rounds", type=int, default=1,
                   help="measure every point this many times, interleaved, and pool them "
                        "(median and best; default 1)")
    p.add_argument("--efficiency", action="store_true",
                   help="instead: the parallel efficiency from pairs of blocks at two thread "
                        "counts in one process (default N = 1e5, 1 and 2 threads; --repeats "
                        "and --rounds do not apply)")
    p.add_argument("--pairs", type=int, default=4,
                   help="pairs of blocks for --efficiency, of processes for --ab (default 4)")
    p.add_argument("--ab", metavar="PYTHON",
                   help="instead: this build against another installed one (the Python of its "
                        "environment, e.g. from benchmarks/install_build.sh COMMIT), alternated "
                        "in --pairs pairs of processes at one --n and --threads (default 1e5, 2): "
                        "the ratio of their rates with its spread")
    p.set_defaults(func=cmd_bench)


def _add_deadline(p, prefix: str) -> None:
    """--deadline-hours of `pyexp sweep` and `pyexp atlas run`: one rule (sweep.deadline_costs;
    the factor is sweep.DEADLINE_COST_FACTOR, spelled out here so that --help imports nothing,
    and tests/test_cli_outputs.py checks they agree)."""
    p.add_argument("--deadline-hours", dest="deadline_hours", type=float,
                   help=prefix + "start no run that would not end within this many hours from "
                        "now, at 1.5 times its cost estimated from the workspace's done runs "
                        "(e.g. the time left of a batch job or a session, so that few runs are "
                        "left half done; while none is done, runs start until the deadline "
                        "itself)")


class _Version(argparse.Action):
    """--version: the version, revision and sources digest that every run records (the
    provenance module imported only when it is asked for)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from . import provenance

        info = provenance.code_info()
        print(f"pyexp {provenance.code_revision()} (sources {info['source_sha256'] or 'unknown'}, "
              f"{info['compiler']}, {info['flags']})")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pyexp", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_Version,
                        help="the version, git revision and sources digest, as runs record them")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_demo, _add_verify, _add_run, _add_sweep, _add_catalog, _add_plot,
                _add_observed, _add_analyse, _add_bench, _add_qstar, _add_atlas,
                _add_velocities, _add_odds):
        add(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .memory import return_freed_memory_to_os  # noqa: PLC0415

    return_freed_memory_to_os()
    try:
        return args.func(args)
    except BrokenPipeError:
        if not _stdout_closed():
            raise                        # another pipe (a worker's, a socket): a real error
        # the reader of the output left (`pyexp catalog query ... | head`): what was computed
        # is saved already; no traceback, and the shell's status for a closed pipe
        # (128 + SIGPIPE), as the command-line tools give. stdout goes to /dev/null so that
        # Python's flush at exit does not fail again.
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone: poll says POLLERR on its write end (a
    flush cannot tell: the failed write may have left nothing to flush). Where poll cannot
    tell (no poll, no file descriptor), stdout is taken to be the pipe: the common case."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))
    except (AttributeError, OSError, ValueError):
        return True


if __name__ == "__main__":
    raise SystemExit(main())
