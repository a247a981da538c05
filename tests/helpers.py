"""Helpers shared by test modules (importable: pyproject.toml puts tests/ on pytest's path)."""


#: the shape classes of Table 1, as the catalogue stores them
CLASSES = ["bilobed", "spherical", "flat", "elongated", "hemispherical", "super-catastrophic"]


def small_catalogue(ws):
    """A catalogue of 16 runs (one failed) over v_imp 50-400 m/s and theta 5-45 deg."""
    from pyexp.catalogue import Catalogue

    cat = Catalogue(ws / "catalog.sqlite")
    k = 0
    for v in (50.0, 100.0, 200.0, 400.0):
        for theta in (5.0, 15.0, 30.0, 45.0):
            rid = f"run{k:02d}"
            status = "failed" if k == 5 else "done"
            cat.upsert_run({"run_id": rid, "status": status, "v_imp": v, "theta_imp": theta,
                            "n_particles": 1000, "radius": 50e3, "t_end": 1e4, "seed": 0,
                            "created_at": f"2026-01-01T00:00:{k:02d}"})
            if status == "done":
                cat.set_outcomes(rid, [{"t": 1e4, "m_lr_ratio": 2.0 - v / 250.0, "b_a": 0.5 + theta / 100,
                                        "c_a": 0.3 + theta / 150, "shape_class": CLASSES[k % 6],
                                        "hit_and_run": False, "n_lr": 500}])
            k += 1
    cat.close()


def runs_beside_an_empty_catalogue(ws, count=3):
    """``count`` finished run directories (ids 0000000000000000, ...) in ``ws`` beside a
    catalogue file cut to 0 bytes (a `touch`, a copy cut short), which SQLite takes for a new
    database: the state in which a writer must index the runs again. Returns ``ws``."""
    import json

    for k in range(count):
        run_dir = ws / f"{k:016x}"
        run_dir.mkdir(parents=True)
        (run_dir / "run.json").write_text(json.dumps({"run_id": run_dir.name, "status": "done"}))
    (ws / "catalog.sqlite").write_bytes(b"")
    return ws


def saved_reference(npz_name: str, maker_name: str):
    """A bit-for-bit reference of tests/data: (the build that made it, its arrays, the maker
    module that evaluates the same thing with the build that imports it)."""
    import importlib.util
    import json
    from pathlib import Path

    import numpy as np

    data = Path(__file__).parent / "data"
    spec = importlib.util.spec_from_file_location(maker_name, data / f"{maker_name}.py")
    maker = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(maker)
    with np.load(data / npz_name) as saved:
        ref = {k: saved[k] for k in saved.files}
    return json.loads(str(ref.pop("meta")))["build"], ref, maker


def evaluate_against_saved(npz_name: str, maker_name: str):
    """(this build's arrays, the saved ones) of a bit-for-bit reference of tests/data, or a
    pytest skip where the build differs from the one that saved it: the bits depend on the
    compiler, its flags and, for -march=native, the CPU."""
    import pytest

    build, ref, maker = saved_reference(npz_name, maker_name)
    if build != maker.build_signature():
        pytest.skip(f"requires the build that made the reference ({build}); this one is "
                    f"{maker.build_signature()}")
    return maker.evaluate(), ref
