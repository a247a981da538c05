"""Equal-mass bodies: both bodies of an impact hold the same number of particles and
exactly the nominal mass 4/3 pi R^3 rho0 of the study (Sect. 3.1); the catalogue records the
requested and the actual counts and M_target; a complete merger reads M_lr / M_target = 2.0
within what escaped."""

import math

import numpy as np
import pytest

from pyexp import config as cfg, ic, remnants, simulation
from pyexp.catalogue import Catalogue
from pyexp.materials import basalt


def nominal(radius):
    return 4.0 / 3.0 * math.pi * radius**3 * basalt().rho0


@pytest.mark.parametrize("n, seed", [(250, 0), (601, 3)])
def test_a_relaxed_sphere_has_exactly_n_particles_and_the_nominal_mass(cache_env, n, seed):
    sphere = ic.relaxed_sphere(n, 50e3, seed=seed, progress=False)
    assert sphere.n == n
    assert sphere.m.sum() == pytest.approx(nominal(50e3), rel=1e-12)
    r = np.linalg.norm(sphere.x - sphere.x.mean(axis=0), axis=1)
    spacing = (4.0 / 3.0 * math.pi * 50e3**3 / n) ** (1 / 3)
    # the cut: the body fills radius R up to a fraction of a spacing
    cut = sphere.info["relaxation"]["cut_radius_m"]
    assert r.max() == pytest.approx(cut, abs=0.5 * spacing)
    assert abs(cut - 50e3) < 0.5 * spacing


def test_the_two_bodies_of_an_impact_are_equal(cache_env):
    # odd: one particle fewer; settling moves particles, never changes masses or counts
    state = ic.impact(50.0, 30.0, 501, progress=False, settling=ic.Settling(enabled=False))
    info = state.info["impact"]
    assert info["n_requested"] == 501 and info["n_particles"] == 500 == state.n
    assert info["n_bodies"] == [250, 250]
    m0, m1 = (float(state.m[state.body == k].sum()) for k in (0, 1))
    assert abs(m0 - m1) <= 1e-12 * m0
    assert m0 == pytest.approx(info["m_target_kg"], rel=1e-12)
    assert info["m_target_kg"] == pytest.approx(nominal(50e3), rel=1e-15)


def test_the_catalogue_records_requested_and_actual_counts_and_the_target_mass(cache_env, tmp_path):
    conf = cfg.from_dict({"impact": {"n_total": 301, "seed": 2},
                          "output": {"t_end": 50.0, "snapshots": 0, "chunk_steps": 20}})
    result = simulation.run(conf, tmp_path, progress=False)
    row = Catalogue(tmp_path / "catalog.sqlite").run(result.run_id)
    assert row["n_requested"] == 301 and row["n_particles"] == 300
    assert row["m_target"] == pytest.approx(nominal(50e3), rel=1e-12)


def test_the_setup_revision_is_part_of_the_run_id():
    conf = cfg.RunConfig()
    rid = cfg.run_id(conf)
    old, cfg.SETUP_REVISION = cfg.SETUP_REVISION, cfg.SETUP_REVISION - 1
    try:
        assert cfg.run_id(conf) != rid
    finally:
        cfg.SETUP_REVISION = old


def test_a_complete_merger_reads_two_within_the_escaped_mass(cache_env, tmp_path):
    """50 m/s at 30 deg (below v_esc = 61 m/s): the bodies merge. Followed to 8e3 s (contact
    after 3.3e3 s, then ~3 t_acc = 4.9e3 s) at 300 particles; the largest remnant holds both bodies but for
    what escaped."""
    conf = cfg.from_dict({"impact": {"n_total": 300, "v_imp": 50.0, "theta_imp": 30.0, "seed": 0},
                          "output": {"t_end": 8e3, "snapshots": 0, "chunk_steps": 500},
                          "late_phase": {"enabled": True}})
    result = simulation.run(conf, tmp_path, progress=False)
    assert result.status == "done"
    final = result.outcomes[-1]
    m_target = nominal(50e3)
    state = __import__("pyexp.snapshots", fromlist=["x"]).read_checkpoint(
        result.run_dir / "checkpoint.hdf5")
    total = float(state.m.sum())
    assert total == pytest.approx(2.0 * m_target, rel=1e-12)
    # the escaped mass counted independently of M_lr: the particles outside the largest remnant
    n_body = int((state.body == 0).sum())
    escaped_particles = state.n - final["n_lr"]
    assert escaped_particles <= 3                          # a merger: at most a few left
    assert final["m_lr_ratio"] == pytest.approx(2.0 - escaped_particles / n_body, abs=1e-12)
    assert final["shape_class"] == "bilobed"
    # and its two lobes show as a waist (measured 0.54-0.56 at 2000 and 4000 particles)
    assert final["waist_ratio"] < 0.9


def _ball(rng, n, radius, centre):
    p = rng.uniform(-1.0, 1.0, (4 * n, 3))
    return p[(p**2).sum(axis=1) < 1.0][:n] * radius + np.asarray(centre)


@pytest.mark.parametrize("n", [1000, 8000])
def test_the_waist_tells_two_lobes_from_one(n):
    rng = np.random.default_rng(1)
    radius = 50e3
    h = radius * (4.0 / 3.0 * math.pi / n) ** (1 / 3)
    contact_binary = np.vstack([_ball(rng, n, radius, [-radius, 0, 0]), _ball(rng, n, radius, [radius, 0, 0])])
    sphere = _ball(rng, 2 * n, radius * 2 ** (1 / 3), [0, 0, 0])
    cigar = _ball(rng, 2 * n, 1.0, [0, 0, 0]) * np.array([3.2 * radius, 0.8 * radius, 0.8 * radius])
    assert remnants.waist_ratio(contact_binary, 1.0, h) < 0.35
    assert remnants.waist_ratio(sphere, 1.0, h) > 0.95
    assert remnants.waist_ratio(cigar, 1.0, h) > 0.85            # long, but one lobe
    # rotating the body changes only where the profile is sampled (every h/4 from its end):
    # the profile is along the body's own long axis
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    assert remnants.waist_ratio(contact_binary @ q.T, 1.0, h) == pytest.approx(
        remnants.waist_ratio(contact_binary, 1.0, h), rel=0.02)


def test_the_waist_is_in_the_outcome():
    rng = np.random.default_rng(2)
    x = np.vstack([_ball(rng, 500, 50e3, [-50e3, 0, 0]), _ball(rng, 500, 50e3, [50e3, 0, 0])])
    m = np.full(len(x), nominal(50e3) / 500)
    out = remnants.outcome(x, m, m_target=nominal(50e3), h=12e3)
    assert out.waist_ratio == pytest.approx(remnants.waist_ratio(x, m, 12e3))
    assert out.as_dict()["waist_ratio"] < 0.5
