"""Snapshots and checkpoints: layout, units, flaws and damage, bit-for-bit restarts, and the
SWIFT format as the community's readers see it (swiftsimio, yt, pynbody; meshio for the XDMF)."""

import json

import h5py
import numpy as np
import pytest

from pyexp import flaws, lattice, provenance, snapshots, sph
from pyexp.materials import basalt
from pyexp.sph import Numerics
from pyexp.state import DERIVED_FIELDS

FIELDS = ("x", "v", "rho", "u", "s", "dmg3") + DERIVED_FIELDS


def _colliding_flawed_bodies():
    # gravity every 5 steps, so that the restart crosses evaluations and the extrapolation
    state = lattice.two_spheres_in_contact(2000, radius=5e3, numerics=Numerics(gravity_every=5))
    mat = basalt()
    volume = 4.0 / 3.0 * np.pi * 5e3**3
    state.set_flaws(flaws.concatenate([
        flaws.seed_flaws(int(np.count_nonzero(state.body == b)), volume, mat.weibull_k,
                         mat.weibull_m, 10 + b) for b in (0, 1)]))
    state.v[:, 0] = np.where(state.body == 0, 150.0, -150.0)
    return state


def test_checkpoint_restart_is_bit_for_bit(tmp_path):
    reference = _colliding_flawed_bodies()
    sph.advance(reference, 40)
    assert reference.damage.max() > 0           # the collision really fractures something

    state = _colliding_flawed_bodies()
    sph.advance(state, 17)
    path = tmp_path / "checkpoint.h5"
    snapshots.write_checkpoint(path, state)
    # something else runs in between (the Fortran work arrays and lists are overwritten)
    other = lattice.sphere(500, 1e3, jitter=0.3)
    sph.advance(other, 3)
    restarted = snapshots.read_checkpoint(path)
    sph.advance(restarted, 23)
    assert restarted.steps == reference.steps and restarted.t == reference.t
    for name in FIELDS:
        assert np.array_equal(getattr(restarted, name), getattr(reference, name)), name
    assert np.array_equal(restarted.flaws.thresholds, reference.flaws.thresholds)
    assert np.array_equal(restarted.flaws.start, reference.flaws.start)


def test_snapshot_layout_units_and_damage(tmp_path):
    state = _colliding_flawed_bodies()
    sph.advance(state, 20)
    path = tmp_path / "snapshot.h5"
    snapshots.write_snapshot(path, state)
    with h5py.File(path, "r") as f:
        assert f["Header"].attrs["NumPart_Total"][0] == state.n
        assert f["Header"].attrs["Time"].shape == (1,) and f["Header"].attrs["Time"][0] == state.t
        for name in ("Coordinates", "Velocities", "Masses", "Densities", "InternalEnergies",
                     "Pressures", "DeviatoricStress", "Damage", "MaterialIDs", "ParticleIDs",
                     "BodyIDs", "SmoothingLengths"):
            assert "units" in f["PartType0"][name].attrs, name
        assert f["PartType0/Coordinates"].shape == (state.n, 3)
        assert f["PartType0/Coordinates"].attrs["units"] == "m"
        assert f["PartType0/Pressures"].attrs["units"] == "Pa"
        assert f["PartType0/Velocities"].attrs["units"] == "m/s"
        assert "Checkpoint" not in f
        np.testing.assert_array_equal(f["Flaws/Start"][...], state.flaws.start)
        np.testing.assert_array_equal(f["PartType0/MaterialIDs"][...], state.mat - 1)
    arrays = snapshots.read_snapshot_arrays(path)
    np.testing.assert_array_equal(arrays["Damage"], state.damage)
    # pressures are those of the stored density, energy and damage (Eq. 12)
    from pyexp.eos import tillotson
    p, _ = tillotson(state.rho, state.u, state.materials[0])
    expected = np.where(p < 0, (1 - state.damage) * p, p)
    np.testing.assert_allclose(arrays["Pressures"], expected, rtol=1e-12, atol=1e-6)
    with pytest.raises(ValueError, match="not a checkpoint"):
        snapshots.read_checkpoint(path)


# --- the SWIFT format, read by the community's readers --------------------------------------

T_SNAP = 1234.5          # s


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    """A small two-body state with velocities, stress and damage, one particle flung far away,
    written as a snapshot (with its XDMF) and as a checkpoint."""
    state = lattice.two_spheres_in_contact(400, radius=50e3)
    rng = np.random.default_rng(3)
    state.v[:, 0] = np.where(state.body == 0, 150.0, -150.0)
    state.v[:, 1:] = rng.normal(0.0, 5.0, (state.n, 2))
    state.s[...] = rng.normal(0.0, 1e6, state.s.shape)
    state.dmg3[...] = rng.uniform(0.0, 1.0, state.n)
    state.u[...] = rng.uniform(0.0, 100.0, state.n)
    state.x[7] = [3.0e7, -2.0e6, 5.0e5]            # an escaping fragment, far from the bodies
    state.t = T_SNAP
    state.steps = 77
    state.info = {"config": {"run_id": "r0123", "impact": {"v_imp": 200.0, "theta_imp": 15.0}},
                  "seed": 4}
    folder = tmp_path_factory.mktemp("swift")
    path = folder / "snap_0003.hdf5"
    snapshots.write_snapshot(path, state)
    snapshots.write_xdmf(path, state.n, state.t)
    checkpoint = folder / "checkpoint.hdf5"
    snapshots.write_checkpoint(checkpoint, state)
    with h5py.File(path, "r") as f:
        shift = f["Header"].attrs["Shift"][...]
        box = f["Header"].attrs["BoxSize"][...]
    return state, path, checkpoint, shift, box


def test_positions_are_shifted_into_a_box_enclosing_all_and_read_back_unshifted(snap):
    state, path, checkpoint, shift, box = snap
    with h5py.File(path, "r") as f:
        xf = f["PartType0/Coordinates"][...]
        assert f["Header"].attrs["Shift"].shape == (3,) and box.shape == (3,)
    np.testing.assert_array_equal(xf, state.x + shift)
    assert np.all(xf >= 0.0) and np.all(xf < box)                # the far fragment too
    assert np.all(box == box[0]) and box[0] > 3.0e7               # a cube enclosing it
    ulp = 4 * np.finfo(float).eps * box[0]
    back = snapshots.read_snapshot_arrays(path)
    np.testing.assert_allclose(back["Coordinates"], state.x, rtol=0, atol=ulp)
    assert back["Time"] == T_SNAP
    np.testing.assert_array_equal(back["Masses"], state.m)
    np.testing.assert_array_equal(back["SmoothingLengths"], np.full(state.n, state.h))
    # a checkpoint gives the exact positions, in both readers
    np.testing.assert_array_equal(snapshots.read_snapshot_arrays(checkpoint)["Coordinates"], state.x)
    np.testing.assert_array_equal(snapshots.read_checkpoint(checkpoint).x, state.x)


def test_checkpoint_written_before_the_shift_still_reads_bit_for_bit(snap, tmp_path):
    state, _, checkpoint, _, _ = snap
    old = tmp_path / "old.hdf5"
    old.write_bytes(checkpoint.read_bytes())
    with h5py.File(old, "r+") as f:              # the layout of format 1 and 2 before the shift
        del f["Checkpoint/x"]
        del f["Header"].attrs["Shift"]
        f["PartType0/Coordinates"][...] = state.x
        for key in ("format", "code_json"):
            del f["Checkpoint"].attrs[key]
    np.testing.assert_array_equal(snapshots.read_checkpoint(old).x, state.x)
    assert provenance.checkpoint_provenance(old) == (1, None)
    fmt, code = provenance.checkpoint_provenance(checkpoint)
    assert fmt == provenance.CHECKPOINT_FORMAT and code == provenance.code_info()


def test_swift_metadata_units_and_descriptions(snap):
    state, path, _, shift, box = snap
    with h5py.File(path, "r") as f:
        hdr = f["Header"].attrs
        for key in ("Time", "Dimension", "Redshift", "Scale-factor", "NumFilesPerSnapshot"):
            assert hdr[key].shape == (1,), key                   # 1-element arrays, as SWIFT
        assert hdr["Dimension"][0] == 3 and hdr["Scale-factor"][0] == 1.0
        assert hdr["Redshift"][0] == 0.0 and hdr["Code"] == b"SWIFT"
        for key in ("NumPart_ThisFile", "NumPart_Total", "NumPart_Total_HighWord", "MassTable"):
            assert hdr[key].shape == (7,), key
        assert list(hdr["NumPart_Total"]) == [state.n, 0, 0, 0, 0, 0, 0]
        assert not hdr["NumPart_Total_HighWord"].any() and not hdr["MassTable"].any()
        for group in ("Units", "InternalCodeUnits"):                # SI in cgs
            assert dict(f[group].attrs) == {k: [v] for k, v in snapshots.SNAPSHOT_UNITS_CGS.items()}
        assert f["Units"].attrs["Unit length in cgs (U_L)"][0] == 100.0
        assert f["Units"].attrs["Unit mass in cgs (U_M)"][0] == 1000.0
        expected = {"Coordinates": (0, 1, 0, 100.0), "Velocities": (0, 1, -1, 100.0),
                    "Masses": (1, 0, 0, 1000.0), "Densities": (1, -3, 0, 1e-3),
                    "InternalEnergies": (0, 2, -2, 1e4), "Pressures": (1, -1, -2, 10.0),
                    "DeviatoricStress": (1, -1, -2, 10.0), "SmoothingLengths": (0, 1, 0, 100.0),
                    "Damage": (0, 0, 0, 1.0), "MaterialIDs": (0, 0, 0, 1.0),
                    "ParticleIDs": (0, 0, 0, 1.0), "BodyIDs": (0, 0, 0, 1.0)}
        assert set(f["PartType0"]) == set(expected)
        for name, (em, el, et, factor) in expected.items():
            a = f["PartType0"][name].attrs
            assert (a["U_M exponent"][0], a["U_L exponent"][0], a["U_t exponent"][0]) == (em, el, et)
            assert a["U_I exponent"][0] == a["U_T exponent"][0] == 0, name
            assert a["h-scale exponent"][0] == a["a-scale exponent"][0] == 0, name
            key = "Conversion factor to CGS (not including cosmological corrections)"
            assert a[key][0] == pytest.approx(factor, rel=1e-15), name
            assert a["Description"] and a["Expression for physical CGS units"], name
        assert f["PartType0/Coordinates"].attrs["Expression for physical CGS units"] == b"  U_L  [ cm ]"
        stress = f["PartType0/DeviatoricStress"].attrs
        assert stress["Component order"] == b"xx, yy, zz, xy, xz, yz"
        assert b"xx, yy, zz, xy, xz, yz" in stress["Description"]
        assert [c.decode() for c in f["SubgridScheme/NamedColumns/DeviatoricStress"]] == \
            ["xx", "yy", "zz", "xy", "xz", "yz"]
        np.testing.assert_array_equal(f["PartType0/ParticleIDs"][...], np.arange(state.n))
        assert b"starting at 0" in f["PartType0/ParticleIDs"].attrs["Description"]
        assert f["Cosmology"].attrs["Cosmological run"][0] == 0
        policy = f["Policy"].attrs
        assert policy["cosmological integration"][0] == 0 and policy["hydro"][0] == 1
        assert policy["self gravity"][0] == 1
        hydro = f["HydroScheme"].attrs
        assert b"Gaussian" in hydro["Kernel function"] and b"3 h" in hydro["Kernel function"]
        assert b"constant (not adaptive)" in hydro["Smoothing length"]
        assert b"Bonet & Lok" in hydro["Scheme"] and b"Sugiura" in hydro["Scheme"]
        params = f["Parameters"].attrs
        assert params["InitialConditions:periodic"] == b"0"
        assert float(params["Numerics:c_cfl"]) == state.numerics.c_cfl
        assert params["Material0:name"] == state.materials[0].name.encode()
        assert float(params["config:impact.v_imp"]) == 200.0 and params["Info:seed"] == b"4"
        assert json.loads(params["json"])["info"] == state.info          # what pyexp reads back
        code = f["Code"].attrs
        info = provenance.code_info()
        for key, value in info.items():
            assert code[key] == (value if isinstance(value, str) else json.dumps(value)), key
        assert json.loads(code["code_info"]) == info
        assert code["Git Revision"] == info["git_revision"].encode()
        assert f["Cells/Counts/PartType0"][0] == state.n
        np.testing.assert_array_equal(f["Cells/Meta-data"].attrs["size"], box)


def test_swiftsimio_reads_si_positions_densities_masses_and_time(snap):
    import swiftsimio
    import unyt

    state, path, _, shift, box = snap
    data = swiftsimio.load(str(path))
    assert data.metadata.time.to_value("s") == T_SNAP
    assert data.metadata.cosmology is None and data.metadata.n_gas == state.n
    np.testing.assert_array_equal(data.metadata.boxsize.to_value("m"), box)
    x = data.gas.coordinates
    assert x.units == unyt.m
    np.testing.assert_allclose(x.to_value("m") - shift, state.x, rtol=0,
                               atol=4 * np.finfo(float).eps * box[0])
    np.testing.assert_allclose(x.to_value("km"), (state.x + shift) / 1e3, rtol=1e-15)
    np.testing.assert_array_equal(data.gas.densities.to_value("kg/m**3"), state.rho)
    np.testing.assert_allclose(data.gas.densities.to_value("g/cm**3"), state.rho / 1e3, rtol=1e-15)
    np.testing.assert_array_equal(data.gas.masses.to_value("kg"), state.m)
    np.testing.assert_array_equal(data.gas.velocities.to_value("m/s"), state.v)
    np.testing.assert_array_equal(data.gas.smoothing_lengths.to_value("m"), np.full(state.n, state.h))
    np.testing.assert_array_equal(data.gas.damage.value, state.damage)
    np.testing.assert_array_equal(data.gas.internal_energies.to_value("J/kg"), state.u)
    for k, name in enumerate(snapshots.STRESS_COMPONENTS):
        np.testing.assert_array_equal(getattr(data.gas.deviatoric_stress, name).to_value("Pa"),
                                      state.s[:, k])
    assert data.metadata.code["Code"] == b"pyexp"


def _yt_check(ds, state, shift, box):
    """What yt must see in the snapshot: time, box, SI units, masses, densities, positions, and
    an SPH projection of the density that integrates to the bodies' mass."""
    assert ds.current_time.to_value("s") == T_SNAP
    np.testing.assert_array_equal(ds.domain_right_edge.to_value("m"), box)
    ad = ds.all_data()
    mass = ad.quantities.total_quantity(("gas", "mass")).to_value("kg")
    assert mass == pytest.approx(state.m.sum(), rel=1e-12)
    np.testing.assert_array_equal(ad["gas", "density"].to_value("kg/m**3"), state.rho)
    np.testing.assert_allclose(ad["gas", "position"].to_value("m") - shift, state.x, rtol=0,
                               atol=4 * np.finfo(float).eps * box[0])
    # the projection of the bodies (the far fragment excluded: its own pixel is of no use here)
    width = 3.0e5
    centre = shift + np.array([0.0, 0.0, 0.0])                    # the contact point
    region = ds.box(ds.arr(centre - width / 2, "m"), ds.arr(centre + width / 2, "m"))
    proj = ds.proj(("gas", "density"), "z", data_source=region, center=ds.arr(centre, "m"))
    pixels = 256
    image = proj.to_frb(ds.quan(width, "m"), pixels, center=ds.arr(centre[:2], "m"))
    sigma = image["gas", "density"].to_value("kg/m**2")
    in_region = state.m[np.all(np.abs(state.x) < width / 2, axis=1)].sum()
    assert sigma.sum() * (width / pixels) ** 2 == pytest.approx(in_region, rel=2e-3)
    assert in_region > 0.99 * state.m.sum()


_NUMPY_2_4 = tuple(int(p) for p in np.__version__.split(".")[:2]) >= (2, 4)


def test_yt_loads_the_snapshot_unchanged(snap):
    """yt.load as a user calls it. yt 4.4.3's SWIFT frontend reads the Header's Dimension and
    Time (and the Policy values) with int() / float() of the 1-element arrays that SWIFT writes
    and swiftsimio requires (it indexes them [0]); NumPy >= 2.4 raises TypeError there, for
    real SWIFT snapshots too. Only that failure is an expected one (with NumPy 2.3, yt.load
    opens this file unchanged and the checks below pass); any other fails the test."""
    import traceback

    import yt

    state, path, _, shift, box = snap
    try:
        ds = yt.load(str(path))
    except TypeError as err:
        where = traceback.extract_tb(err.__traceback__)[-1]
        if _NUMPY_2_4 and "only 0-dimensional arrays" in str(err) and \
                where.filename.endswith("frontends/swift/data_structures.py") and \
                where.name == "_parse_parameter_file":
            pytest.xfail(f"yt's SWIFT frontend with NumPy {np.__version__}: {where.line}: {err}")
        raise
    assert type(ds).__name__ == "SwiftDataset"
    _yt_check(ds, state, shift, box)


def test_yt_reads_masses_densities_and_projects_the_bodies_mass(snap, monkeypatch):
    """yt's reading of the data, with only its header parsing helped past the NumPy >= 2.4 issue
    of test_yt_loads_the_snapshot_unchanged (1-element header values given as scalars)."""
    import yt
    from yt.frontends.swift.data_structures import SwiftDataset

    plain = SwiftDataset._get_info_attributes

    def scalars(self, group):
        return {k: v[0] if isinstance(v, np.ndarray) and v.shape == (1,) else v
                for k, v in plain(self, group).items()}

    monkeypatch.setattr(SwiftDataset, "_get_info_attributes", scalars)
    state, path, _, shift, box = snap
    ds = yt.load(str(path))
    assert type(ds).__name__ == "SwiftDataset"
    assert ds.length_unit.to_value("m") == 1.0 and ds.mass_unit.to_value("kg") == 1.0
    _yt_check(ds, state, shift, box)


def test_pynbody_reads_si_units_and_the_time_in_seconds(snap):
    import pynbody

    state, path, _, shift, box = snap
    sim = pynbody.load(str(path))
    assert type(sim).__name__ == "SwiftSnap" and len(sim) == state.n
    assert sim.properties["time"].in_units("s") == pytest.approx(T_SNAP, rel=1e-15)
    assert sim.properties["time"].in_units("yr") == pytest.approx(T_SNAP / 3.15576e7, rel=1e-3)
    assert sim["pos"].units.ratio("m") == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(sim["pos"].in_units("m"), state.x + shift, rtol=1e-15)
    np.testing.assert_allclose(sim["mass"].in_units("kg"), state.m, rtol=1e-15)
    np.testing.assert_allclose(sim["rho"].in_units("kg m**-3"), state.rho, rtol=1e-15)
    np.testing.assert_allclose(sim["vel"].in_units("m s**-1"), state.v, rtol=1e-15, atol=1e-12)
    np.testing.assert_allclose(sim["smooth"].in_units("m"), state.h, rtol=1e-15)


def test_meshio_reads_the_xdmf(snap):
    import meshio

    state, path, _, shift, _ = snap
    xdmf = path.with_suffix(".xdmf")
    assert xdmf.read_text().count("PartType0/Coordinates") == 1
    with meshio.xdmf.TimeSeriesReader(xdmf) as reader:
        points, cells = reader.read_points_cells()
        t, point_data, _ = reader.read_data(0)
    assert reader.num_steps == 1 and t == T_SNAP
    np.testing.assert_array_equal(points, state.x + shift)
    assert [c.type for c in cells] == ["vertex"]
    np.testing.assert_array_equal(np.ravel(cells[0].data), np.arange(state.n))
    np.testing.assert_array_equal(point_data["Density (kg/m^3)"], state.rho)
    np.testing.assert_array_equal(point_data["Damage"], state.damage)
    np.testing.assert_array_equal(point_data["Velocity (m/s)"], state.v)
    np.testing.assert_array_equal(point_data["BodyID"], state.body)
    assert point_data["Pressure (Pa)"].shape == (state.n,)
