"""The verification report: run the registered problems and write what they measured.

``run_all`` runs the problems of ``pyexp.verification.registry.PROBLEMS`` (the quick ones, or
all), prints one line each and returns {name: figures, passed, checked, bound};
``write_report`` turns that into report.md and verification.png. The references of the
problems are in the headers of ``problems.py`` and ``studies.py``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .registry import PROBLEMS

__all__ = ["run_all", "write_report"]


def run_all(names=None, slow=False, echo=print) -> dict:
    """Runs the problems (the quick ones, or all with slow=True), prints one line each, and
    returns {name: figures}."""
    results = {}
    if names is None:
        names = [k for k, p in PROBLEMS.items() if slow or not p.slow]
    for name in names:
        problem = PROBLEMS[name]
        key, bound, text = problem.figure, problem.bound, problem.description
        t0 = time.perf_counter()
        fig = problem.function()
        value = fig[key]
        ok = problem.passed(value)
        results[name] = dict(fig, passed=ok, checked=key, bound=bound)
        echo(f"{name:15s} {key} = {value:+.3e} (bound {bound:.0e}) {'ok' if ok else 'FAILED'}"
             f"  [{time.perf_counter() - t0:.1f} s]  {text}")
    return results


def write_report(results: dict, out_dir, title="pyexp verification") -> Path:
    """A short Markdown report of ``run_all``'s results: one row per problem (its figure of
    merit, the bound, pass or fail, what it checks), a figure of |figure| / bound per problem
    (log scale; below 1 passes), and every figure of every problem in ``verification.json``.
    Returns the path of ``report.md``."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "verification.json").write_text(json.dumps(results, indent=2, default=float))
    names = list(results)
    ratios = [max(abs(results[n][results[n]["checked"]]) / results[n]["bound"], 1e-17) for n in names]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(names) + 1.2), constrained_layout=True)
    colours = ["tab:green" if results[n]["passed"] else "tab:red" for n in names]
    ax.barh(names, ratios, color=colours)
    ax.axvline(1.0, color="k", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("|figure of merit| / bound (below 1 passes)")
    ax.invert_yaxis()
    ax.set_title(title)
    fig.savefig(out_dir / "verification.png", dpi=110)
    plt.close(fig)
    lines = [f"# {title}", "", f"{sum(r['passed'] for r in results.values())} of {len(results)} "
             "problems within their bounds.", "", "![figures of merit](verification.png)", "",
             "| problem | figure of merit | value | bound | result | what it checks |",
             "|---|---|---|---|---|---|"]
    for n in names:
        r = results[n]
        text = PROBLEMS[n].description if n in PROBLEMS else ""
        lines.append(f"| {n} | {r['checked']} | {r[r['checked']]:.3e} | {r['bound']:.0e} | "
                     f"{'pass' if r['passed'] else '**FAIL**'} | {text} |")
    lines += ["", "All figures of every problem: `verification.json` beside this file."]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
