"""Which code made a result: the build's revision in every output, checkpoints that
refuse another revision's resume, stale runs listed and recomputed without losing anything."""

import json
import re
import subprocess
from pathlib import Path

import h5py
import pytest

from pyexp import cli, config as cfg, provenance, simulation, snapshots, sweep
from pyexp.catalogue import Catalogue

ROOT = Path(__file__).resolve().parents[1]

TINY = {"impact": {"n_total": 300, "v_imp": 200.0, "theta_imp": 15.0, "seed": 1},
        "output": {"t_end": 200.0, "snapshots": 2, "chunk_steps": 20}}


def _git(*args):
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def test_the_version_is_written_once_and_the_build_names_its_revision():
    meson = (ROOT / "meson.build").read_text()
    (version,) = re.findall(r"version\s*:\s*'([^']+)'", meson.split("meson_version")[0])
    assert provenance.code_info()["version"] == version
    import pyexp

    assert pyexp.__version__ == version
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject and not re.search(r"^version\s*=", pyproject, re.M)
    info = provenance.code_info()
    for key in ("git_revision", "git_dirty", "compiler", "flags", "native", "portable"):
        assert key in info
    assert info["compiler"].startswith("gcc") and "-fopenmp" in info["flags"]
    assert info["native"] == ("-march=native" in info["flags"])
    assert info["portable"] == ("-ffp-contract=off" in info["flags"])
    head = _git("rev-parse", "HEAD")
    if head is None:
        pytest.skip("requires a git checkout: outside one the build records the revision as unknown")
    assert info["git_revision"] == head


def test_labels_tell_revisions_and_uncommitted_changes_apart():
    base = {"version": "1.0", "git_revision": "a" * 40, "git_dirty": False, "git_diff_sha256": "",
            "source_sha256": "1" * 16}
    assert provenance.revision_label(base) == "1.0+gaaaaaaaa"
    dirty = dict(base, git_dirty=True, git_diff_sha256="0123456789abcdef")
    assert provenance.revision_label(dirty) == "1.0+gaaaaaaaa.dirty01234567"


def test_the_same_code_is_the_same_sources_whatever_git_says():
    base = {"version": "1.0", "git_revision": "a" * 40, "git_dirty": False, "source_sha256": "1" * 16}
    assert provenance.same_code(base, dict(base))
    # a commit of documentation moves the revision, not the sources: the same code
    assert provenance.same_code(base, dict(base, git_revision="b" * 40, git_dirty=True))
    # a tree without git still resumes its own runs
    assert provenance.same_code(dict(base, git_revision="unknown"), dict(base, git_revision="unknown"))
    assert not provenance.same_code(base, dict(base, source_sha256="2" * 16))
    assert not provenance.same_code(None, base)
    assert not provenance.same_code(dict(base, source_sha256=""), dict(base, source_sha256=""))


def test_the_source_digest_covers_the_kernels_and_the_package_only(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("wbi", ROOT / "pyexp" / "_write_build_info.py")
    wbi = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(wbi)
    for name in ("fortran/a.f90", "pyexp/b.py", "meson.build", "README.md", "tests/test_c.py"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("x\n")
    first = wbi.source_digest(tmp_path)
    (tmp_path / "README.md").write_text("changed\n")
    (tmp_path / "tests/test_c.py").write_text("changed\n")
    assert wbi.source_digest(tmp_path) == first
    (tmp_path / "fortran/a.f90").write_text("changed\n")
    assert wbi.source_digest(tmp_path) != first
    # the installed build's digest is that of this source tree
    assert provenance.code_info()["source_sha256"] == wbi.source_digest(ROOT)


@pytest.fixture(scope="module")
def done_run(cache_env, tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    result = simulation.run(cfg.from_dict(TINY), ws, progress=False)
    assert result.status == "done"
    return ws, result


def test_every_output_records_the_code(done_run):
    ws, result = done_run
    here = provenance.code_info()
    record = json.loads((result.run_dir / "run.json").read_text())
    assert record["code"] == here and record["code_revision"] == provenance.code_revision()
    row = Catalogue(ws / "catalog.sqlite").run(result.run_id)
    assert row["code_revision"] == provenance.code_revision()
    assert row["code_source"] == here["source_sha256"] and len(here["source_sha256"]) == 16
    assert row["setup_revision"] == cfg.SETUP_REVISION == record["setup_revision"]
    assert json.loads(row["code_build"])["flags"] == here["flags"]
    fmt, code = provenance.checkpoint_provenance(result.run_dir / "checkpoint.hdf5")
    assert fmt == provenance.CHECKPOINT_FORMAT and code == here
    snap = sorted((result.run_dir / "snapshots").glob("snap_*.hdf5"))[-1]
    with h5py.File(snap, "r") as f:
        written = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f["Code"].attrs.items()}
    assert here["git_revision"] in {str(v) for v in written.values()}


def _pretend_written_by_another_revision(checkpoint):
    with h5py.File(checkpoint, "r+") as f:
        code = dict(provenance.code_info(), git_revision="f" * 40, git_dirty=False, git_diff_sha256="",
                    source_sha256="f" * 16)
        f["Checkpoint"].attrs["code_json"] = json.dumps(code)
    return code


def test_a_checkpoint_of_another_revision_is_refused_unless_allowed(cache_env, tmp_path, capsys):
    ws = tmp_path / "ws"
    conf = cfg.from_dict(TINY)
    first = simulation.run(conf, ws, progress=False, max_wall_seconds=0.0)
    assert first.status == "interrupted"
    checkpoint = first.run_dir / "checkpoint.hdf5"
    _pretend_written_by_another_revision(checkpoint)
    before = checkpoint.read_bytes()
    with pytest.raises(simulation.CodeChanged, match="f" * 8):
        simulation.run(conf, ws, progress=False)
    args = ["run", "--workspace", str(ws), "--quiet", "--n", "300", "--seed", "1",
            "--t-end", "200", "--snapshots", "2", "--set", "output.chunk_steps=20"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "--allow-code-change" in err and "ffffffff" in err
    assert json.loads((first.run_dir / "run.json").read_text())["status"] == "interrupted"
    assert checkpoint.read_bytes() == before                 # the refusal touched nothing
    # an old checkpoint without a format version is refused the same way
    with h5py.File(checkpoint, "r+") as f:
        del f["Checkpoint"].attrs["format"]
        del f["Checkpoint"].attrs["code_json"]
    assert "format 1" in simulation.checkpoint_code_problem(first.run_dir)
    _pretend_written_by_another_revision(checkpoint)
    assert cli.main(args + ["--allow-code-change"]) == 0
    record = json.loads((first.run_dir / "run.json").read_text())
    assert record["status"] == "done" and record["allow_code_change"] is True
    (change,) = record["code_changes"]
    assert change["checkpoint_code"]["git_revision"] == "f" * 40
    assert change["resumed_with"] == provenance.code_info()
    assert Catalogue(ws / "catalog.sqlite").run(first.run_id)["allow_code_change"] == 1


def test_stale_runs_are_listed_and_recomputed_without_deleting_anything(cache_env, tmp_path, capsys):
    ws = tmp_path / "ws"
    conf = cfg.from_dict(TINY)
    result = simulation.run(conf, ws, progress=False)
    # the run was made "by another revision"
    record_path = result.run_dir / "run.json"
    record = json.loads(record_path.read_text())
    record["code"] = dict(record["code"], git_revision="e" * 40, source_sha256="e" * 16)
    record["code_revision"] = provenance.revision_label(record["code"])
    record_path.write_text(json.dumps(record))
    assert cli.main(["catalog", "rebuild", "--workspace", str(ws)]) == 0
    capsys.readouterr()
    assert cli.main(["catalog", "list", "--stale", "--workspace", str(ws)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("1 runs made by other code") and result.run_id in out
    # a plain sweep leaves it alone; --recompute-stale moves it aside and computes it again
    report = sweep.sweep([conf], ws, workers=1, progress=False)
    assert report.skipped == 1 and report.computed == 0 and report.stale_kept == [result.run_id]
    report = sweep.sweep([conf], ws, workers=1, progress=False, recompute_stale=True)
    assert report.computed == 1 and not report.failed
    ((rid, kept),) = report.superseded
    assert rid == result.run_id and kept.parent == ws / "superseded"
    assert json.loads((kept / "run.json").read_text())["code"]["git_revision"] == "e" * 40
    assert (kept / "checkpoint.hdf5").exists() and list((kept / "snapshots").glob("*.hdf5"))
    fresh = json.loads(record_path.read_text())
    assert fresh["status"] == "done" and fresh["code"] == provenance.code_info()
    assert cli.main(["catalog", "list", "--stale", "--workspace", str(ws)]) == 0
    assert capsys.readouterr().out.startswith("0 runs made by other code")
    # the superseded directory is not taken for a run of the workspace
    assert cli.main(["catalog", "rebuild", "--workspace", str(ws)]) == 0
    assert len(Catalogue(ws / "catalog.sqlite").runs()) == 1


def test_a_sweep_reports_a_checkpoint_of_another_revision_without_computing_it(cache_env, tmp_path):
    ws = tmp_path / "ws"
    conf = cfg.from_dict(TINY)
    first = simulation.run(conf, ws, progress=False, max_wall_seconds=0.0)
    _pretend_written_by_another_revision(first.run_dir / "checkpoint.hdf5")
    report = sweep.sweep([conf], ws, workers=1, progress=False)
    ((rid, why),) = report.failed
    assert rid == first.run_id and "--allow-code-change" in why and report.computed == 0
    assert json.loads((first.run_dir / "run.json").read_text())["status"] == "interrupted"


def test_recompute_stale_moves_aside_the_runs_of_an_older_setup(cache_env, tmp_path):
    """A run made under another SETUP_REVISION has an id no configuration reaches any more;
    --recompute-stale over its conditions moves it aside, so that no figure shows both."""
    ws = tmp_path / "ws"
    conf = cfg.from_dict(TINY)
    old_revision = cfg.SETUP_REVISION
    cfg.SETUP_REVISION = old_revision - 1
    try:
        old = simulation.run(conf, ws, progress=False, max_wall_seconds=0.0)
    finally:
        cfg.SETUP_REVISION = old_revision
    assert old.run_id != cfg.run_id(conf)
    assert simulation.current_run_id(old.run_dir) == cfg.run_id(conf)
    report = sweep.sweep([conf], ws, workers=1, progress=False, recompute_stale=True)
    assert [rid for rid, _ in report.superseded] == [old.run_id] and report.computed == 1
    assert not old.run_dir.exists() and (ws / cfg.run_id(conf) / "run.json").exists()
    assert [p.name.split(".")[0] for p in (ws / "superseded").iterdir()] == [old.run_id]
