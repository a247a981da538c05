"""HDF5 snapshots in the SWIFT snapshot format (DESIGN.md), their XDMF side files, and
checkpoints of a ParticleState.

Snapshot (``write_snapshot``): a single-file, non-cosmological SWIFT snapshot that swiftsimio,
yt's SWIFT frontend and pynbody open unchanged (tests/test_snapshots.py loads one with each;
yt 4.4.3 only with NumPy < 2.4: its SWIFT frontend calls int() on the 1-element header arrays
that SWIFT writes and swiftsimio requires, which NumPy 2.4 refuses, for SWIFT's own files too):

- ``/Header``: SWIFT's header, single values as 1-element arrays as SWIFT writes them (``Time`` in
  s, ``Dimension``, ``BoxSize`` (3), ``Redshift`` 0, ``Scale-factor`` 1, ``MassTable`` (0: the
  masses are per particle), ``NumPart_ThisFile``, ``NumPart_Total``,
  ``NumPart_Total_HighWord``, ``TotalNumberOfParticles``, ``NumFilesPerSnapshot`` 1, ...;
  7 particle types, only type 0 (gas, SWIFT's SPH particles) used), ``Code`` = "SWIFT" (the
  *format*: yt recognises a SWIFT file by it; the program that wrote the file is ``/Code``),
  ``Shift`` and ``Steps`` (integrator steps).
- ``/Units`` and ``/InternalCodeUnits``: SWIFT's five unit keys in cgs; the internal and
  snapshot units are SI: U_M = 1000 g (kg), U_L = 100 cm (m), U_t = 1 s, U_I = 1 A, U_T = 1 K.
- ``/PartType0/{Coordinates, Velocities, Masses, Densities, InternalEnergies, Pressures,
  DeviatoricStress, Damage, MaterialIDs, ParticleIDs, BodyIDs, SmoothingLengths}``, float64
  (the IDs int), each with SWIFT's unit attributes (``U_M exponent`` ... ``U_T exponent``,
  ``h-scale exponent`` 0, ``a-scale exponent`` 0, ``Conversion factor to CGS (not including
  cosmological corrections)``, ``... to physical CGS (including cosmological corrections)``,
  ``Expression for physical CGS units``, ``Value stored as physical`` 1, ``Description``) and
  the project's SI unit string ``units``. ``DeviatoricStress`` holds the 6 independent
  components of the symmetric traceless tensor in the order xx, yy, zz, xy, xz, yz (its
  ``Description`` and ``Component order`` say so, and ``/SubgridScheme/NamedColumns`` names
  the columns, so that swiftsimio offers ``gas.deviatoric_stress.xx`` ...). ``ParticleIDs``
  start at 0: the row of the particle in the simulation's state (SWIFT leaves the IDs to the
  initial conditions; any unique integers are valid). ``MaterialIDs`` index the
  ``Material<k>:...`` entries of ``/Parameters`` (0-based), ``BodyIDs`` the body a particle
  started in.
- Positions are shifted into the box: ``Coordinates = x + Header/Shift`` lies in
  [0, BoxSize) (readers assume so, yt indexes particles in that box). ``BoxSize`` is a cube
  that encloses every particle of this snapshot, however far it flew, with a margin; ``Shift``
  (3 doubles, m; SWIFT's own name for the shift it applies to its initial conditions, with
  the same sign) centres the particles' bounding box in it. The simulation's positions are
  ``Coordinates - Shift``: ``read_snapshot_arrays`` and ``read_checkpoint`` return them so,
  the Python API is SI and unshifted. Snapshot positions read back that way can differ from
  the state's by round-off (1 ulp of BoxSize); a checkpoint also stores the exact ones.
- ``/Cosmology`` (``Cosmological run`` 0, a = 1), ``/Policy`` (SWIFT's engine policies:
  ``hydro`` 1, ``self gravity`` as the numerics, ``cosmological integration`` 0, ...),
  ``/HydroScheme`` (the Bonet-Lok corrected elastic-solid SPH of Sugiura et al. 2018, the
  Gaussian kernel truncated (tapered) at ``kernel_support`` h (3 h), a constant smoothing length
  (not adaptive), the artificial viscosity), ``/GravityScheme`` (with self-gravity),
  ``/SubgridScheme`` (the named columns; no subgrid physics).
- ``/Parameters``: SWIFT keeps the run's parameters as ``Section:name`` string attributes;
  here ``InitialConditions:periodic`` (0), ``Numerics:<field>``, ``Material<k>:<field>`` and the
  state's ``info`` (the run's resolved configuration as ``config:impact.v_imp`` ...), the
  values as JSON text. The attribute ``json`` holds the same as one JSON document (materials,
  numerics, info), which pyexp reads back.
- ``/Code``: ``pyexp.provenance.code_info()``, every key as an attribute (strings; ``code_info``
  the whole as JSON), the older ``Version``, ``Compiler``, ``CompilerFlags``, ``BuildType``,
  and SWIFT's keys (``Code`` = "pyexp", ``Code Version``, ``Git Revision``, ``Compiler Name``,
  ``CFLAGS``, ``HDF5 library version``, ...).
- ``/Cells``: SWIFT's top-level cell index with a single cell (the whole box, the particles in
  file order), so that swiftsimio's masks and pynbody's region loading work.
- ``/Flaws/{Start, Thresholds}``: the Weibull flaws of the fracture model (CSR).

Pressures are evaluated from the stored density, energy and damage (Eq. 12), so they are
consistent with them; they differ slightly from ``ParticleState.p``, which the integrator keeps
from the step's predicted state (Appendix A).

XDMF (``write_xdmf``): ``snap_NNNN.xdmf`` beside ``snap_NNNN.hdf5``, an XDMF 3 temporal
collection with one grid at ``Time`` t (Polyvertex topology whose connectivity is
``ParticleIDs``, the shifted ``Coordinates`` as geometry, the scalar and vector fields as
attributes), read by ParaView / VTK (checked with VTK's ``vtkXdmfReader``) and by
``meshio.xdmf.TimeSeriesReader`` (not ``meshio.read``, which reads no temporal collection).
``DeviatoricStress`` is left out: XDMF's ``Tensor6`` orders the components xx, xy, xz, yy, yz, zz,
not as the file does, and VTK reads a 6-column ``Matrix`` as one tuple.

Checkpoint (``write_checkpoint``): the same file plus ``/Checkpoint`` with every array and counter
the integrator reuses (derivatives of the last evaluation, gravity and its rate, D^(1/3), the
damage bound) and the unshifted positions ``x``, so that a run read back continues bit for bit;
its attributes ``format`` and ``code_json`` (``pyexp.provenance.checkpoint_attributes()``) say
which code wrote it (``pyexp.provenance.checkpoint_provenance``).
"""

from __future__ import annotations

import io
import json
import os
import sys
from dataclasses import asdict, fields
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .materials import Material
from .sph import Numerics
from .rundir import is_temporary, temporary_name  # noqa: F401  (is_temporary: public here too)
from .state import DERIVED_FIELDS, ParticleState

__all__ = ["save_snapshot", "save_checkpoint", "is_temporary", "write_snapshot", "write_checkpoint",
           "read_checkpoint", "read_snapshot_arrays", "box_and_shift", "write_xdmf", "SNAPSHOT_UNITS_CGS", "STRESS_COMPONENTS"]

#: the snapshot's (and internal) units: SI, as SWIFT states units, in cgs
SNAPSHOT_UNITS_CGS = {
    "Unit mass in cgs (U_M)": 1000.0,
    "Unit length in cgs (U_L)": 100.0,
    "Unit time in cgs (U_t)": 1.0,
    "Unit current in cgs (U_I)": 1.0,
    "Unit temperature in cgs (U_T)": 1.0,
}
#: the columns of DeviatoricStress (and of ParticleState.s)
STRESS_COMPONENTS = ("xx", "yy", "zz", "xy", "xz", "yz")

# SWIFT's particle types (swift_type_count = 7); pyexp uses type 0 (gas: the SPH particles)
_NUM_TYPES = 7
_PART_TYPE_NAMES = ("Gas", "DM", "DMBackground", "Sink", "Stars", "BH", "Neutrino")
# base units in SWIFT's order: (internal symbol, value in cgs, cgs symbol)
_BASE_UNITS = tuple((key.split("(")[1][:-1], SNAPSHOT_UNITS_CGS[key], cgs) for key, cgs in zip(
    SNAPSHOT_UNITS_CGS, ("g", "cm", "s", "A", "K")))
# SWIFT's engine policies in the order it writes them (engine_policy_names[2:])
_POLICIES = ("steal", "keep", "block", "cpu tight", "mpi", "numa affinity", "hydro", "self gravity",
             "external gravity", "cosmological integration", "drift everything",
             "reconstruct multi-poles", "temperature", "cooling", "stars", "structure finding",
             "star formation", "feedback", "black holes", "fof search", "time-step limiter",
             "time-step sync", "csds", "line of sight", "sink", "rt", "power spectra")

_LENGTH, _MASS, _SPEED = (0, 1, 0, 0, 0), (1, 0, 0, 0, 0), (0, 1, -1, 0, 0)
_DENSITY, _ENERGY, _PRESSURE = (1, -3, 0, 0, 0), (0, 2, -2, 0, 0), (1, -1, -2, 0, 0)
_NONE = (0, 0, 0, 0, 0)

_PARTICLE_DATASETS = {
    # name: (ParticleState attribute, exponents of (U_M, U_L, U_t, U_I, U_T), SI unit, description)
    "Coordinates": ("x", _LENGTH, "m",
                    "Positions of the particles, shifted into [0, BoxSize) by Header/Shift: the "
                    "simulation's positions are Coordinates - Shift"),
    "Velocities": ("v", _SPEED, "m/s", "Velocities of the particles (x, y, z)"),
    "Masses": ("m", _MASS, "kg", "Masses of the particles"),
    "Densities": ("rho", _DENSITY, "kg/m^3", "SPH densities of the particles (integrated "
                  "continuity equation, Sugiura et al. 2018 Eq. 1)"),
    "InternalEnergies": ("u", _ENERGY, "J/kg", "Specific internal energies of the particles"),
    "Pressures": ("p", _PRESSURE, "Pa",
                  "Pressures of the particles: the Tillotson equation of state of the stored "
                  "density and energy, tension reduced by (1 - Damage) (Eq. 12)"),
    "DeviatoricStress": ("s", _PRESSURE, "Pa (xx, yy, zz, xy, xz, yz)",
                         "Deviatoric stress tensor S^ab of the particles (symmetric, traceless), "
                         "its 6 independent components in the column order xx, yy, zz, xy, xz, yz"),
    "Damage": ("damage", _NONE, "1", "Tensile damage D of the particles, 0 (intact) to 1 "
               "(fully damaged; Grady & Kipp 1980, Benz & Asphaug 1995)"),
    "MaterialIDs": ("material_ids", _NONE, "1", "Material of the particles: k of the "
                    "Material<k>:... entries of /Parameters (0-based)"),
    "ParticleIDs": ("particle_ids", _NONE, "1", "Unique particle identifiers, starting at 0: the "
                    "row of the particle in the simulation's state (constant in a run)"),
    "BodyIDs": ("body", _NONE, "1", "The body each particle started in (0, 1, ...)"),
    "SmoothingLengths": ("smoothing_lengths", _LENGTH, "m",
                         "Smoothing lengths h of the particles: constant and equal for all "
                         "(not adaptive); the Gaussian kernel reaches kernel_support h"),
}

_CHECKPOINT_UNITS = {"p": "Pa", "p_intact": "Pa", "cs": "m/s", "acc": "m/s^2", "drho": "kg/m^3/s",
                     "du": "J/kg/s", "ds": "Pa/s", "ddmg3": "1/s", "damage_bound": "1",
                     "grav": "m/s^2", "grav_rate": "m/s^3", "pot": "J/kg", "dmg3": "1",
                     "fixed": "1", "mat": "1",
                     "x": "m (the state's positions, unshifted, bit for bit)"}


def _parameters(state: ParticleState) -> dict:
    return {"materials": [asdict(m) for m in state.materials], "numerics": asdict(state.numerics),
            "info": state.info}


def _pressures(state: ParticleState) -> np.ndarray:
    """The pressure the kernels use: Tillotson, relieved by damage in tension (Eq. 12, the
    kernels' own function, so the snapshot's Pressures are theirs bit for bit)."""
    from .eos import damage_relieved_pressure, tillotson

    p = np.empty(state.n)
    for slot, material in enumerate(state.materials, start=1):
        sel = state.mat == slot
        p[sel] = tillotson(state.rho[sel], state.u[sel], material)[0]
    return damage_relieved_pressure(p, state.dmg3)


def box_and_shift(x: np.ndarray, h: float = 0.0, support: float = 3.0):
    """(BoxSize (3,), Shift (3,)) of positions ``x`` (N, 3): a cube enclosing every finite
    position with a margin (5 % of the extent and the kernel reach ``support h`` on each side),
    and the shift that centres the particles' bounding box in it (``x + Shift`` in
    [0, BoxSize))."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    finite = x[np.all(np.isfinite(x), axis=1)]
    if finite.shape[0] == 0:
        return np.ones(3), np.full(3, 0.5)
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    extent = float((hi - lo).max())
    margin = 0.05 * extent + support * max(float(h), 0.0)
    side = extent + 2.0 * margin
    if not side > 0.0:                      # one particle, h = 0
        side = max(1.0, 1e-6 * float(np.abs(finite).max()))
    box = np.full(3, side)
    shift = 0.5 * side - 0.5 * (lo + hi)
    return box, shift


def _s(text: str) -> np.bytes_:
    """A fixed-length string attribute, as SWIFT writes them (what yt and swiftsimio decode)."""
    return np.bytes_(str(text).encode("utf-8"))


def _i(value) -> np.ndarray:
    return np.array([value], dtype=np.int32)


def _d(value) -> np.ndarray:
    return np.array([value], dtype=np.float64)


def _f(value) -> np.ndarray:
    return np.array([value], dtype=np.float32)


def _json_text(value) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _flatten(name: str, value, out: dict) -> None:
    """``out[name.key.subkey...] = JSON text`` of the leaves of ``value``."""
    if isinstance(value, dict) and value:
        for key, item in value.items():
            _flatten(f"{name}{key}" if name.endswith(":") else f"{name}.{key}", item, out)
    else:
        out[name] = _json_text(value)


def _unit_attributes(dataset, exponents, si_unit: str, description: str) -> None:
    a = dataset.attrs
    for (symbol, _, _), e in zip(_BASE_UNITS, exponents):
        a[f"{symbol} exponent"] = _f(float(e))
    a["h-scale exponent"] = _f(0.0)
    a["a-scale exponent"] = _f(0.0)
    factor = 1.0
    for (_, cgs, _), e in zip(_BASE_UNITS, exponents):
        if e:
            factor *= cgs ** e
    a["Conversion factor to CGS (not including cosmological corrections)"] = _d(factor)
    a["Conversion factor to physical CGS (including cosmological corrections)"] = _d(factor)
    a["Expression for physical CGS units"] = _s(_cgs_expression(exponents))
    a["Lossy compression filter"] = _s("None")
    a["Value stored as physical"] = _i(1)
    a["Property can be converted to comoving"] = _i(1)
    a["Description"] = _s(description)
    a["units"] = si_unit


def _power(symbol: str, e: float) -> str:
    return f"{symbol} " if e == 1 else (f"{symbol}^{int(e)} " if float(e).is_integer()
                                        else f"{symbol}^{e:7.4f} ")


def _cgs_expression(exponents) -> str:
    """SWIFT's ``units_general_cgs_conversion_string`` (a-exponent 0, no h-factors)."""
    if not any(exponents):
        return "[ - ] "
    internal = "".join(_power(sym, e) for (sym, _, _), e in zip(_BASE_UNITS, exponents) if e)
    cgs = "".join(_power(sym, e) for (_, _, sym), e in zip(_BASE_UNITS, exponents) if e)
    return f"  {internal} [ {cgs}]"


def _material_ids(state):
    return (state.mat - 1).astype(np.int32)


def _write_header(f, state: ParticleState, box, shift) -> None:
    counts = np.zeros(_NUM_TYPES, dtype=np.int64)
    counts[0] = state.n
    hdr = f.create_group("Header")
    a = hdr.attrs
    a["BoxSize"] = np.asarray(box, dtype=np.float64)
    a["Time"] = _d(state.t)
    a["Dimension"] = _i(3)
    a["Redshift"] = _d(0.0)
    a["Scale-factor"] = _d(1.0)
    a["Code"] = _s("SWIFT")
    config = state.info.get("config") if isinstance(state.info, dict) else None
    run_name = config.get("run_id") if isinstance(config, dict) else None
    a["RunName"] = _s(f"pyexp {run_name}" if run_name else "pyexp")
    a["Shift"] = np.asarray(shift, dtype=np.float64)
    a["PartTypeNames"] = np.array([n.encode() for n in _PART_TYPE_NAMES])
    a["SnapshotDate"] = _s(datetime.now(timezone.utc).strftime("%H:%M:%S %Y-%m-%d UTC"))
    a["NumPart_ThisFile"] = counts
    a["NumPart_Total"] = (counts & 0xFFFFFFFF).astype(np.uint32)
    a["NumPart_Total_HighWord"] = (counts >> 32).astype(np.uint32)
    a["TotalNumberOfParticles"] = counts
    a["MassTable"] = np.zeros(_NUM_TYPES)
    a["Flag_Entropy_ICs"] = np.zeros(_NUM_TYPES, dtype=np.uint32)
    a["NumFilesPerSnapshot"] = _i(1)
    a["ThisFile"] = _i(0)
    a["SelectOutput"] = _s("Default")
    a["Virtual"] = _i(0)
    a["CanHaveTypes"] = (np.arange(_NUM_TYPES) == 0).astype(np.int32)
    a["OutputType"] = _s("FullVolume")
    a["Steps"] = np.array([state.steps], dtype=np.int64)


def _write_units(f) -> None:
    for group in ("Units", "InternalCodeUnits"):
        g = f.create_group(group)
        for key, value in SNAPSHOT_UNITS_CGS.items():
            g.attrs[key] = _d(value)


def _write_code(f) -> None:
    from .provenance import code_info  # noqa: PLC0415

    info = code_info()
    g = f.create_group("Code").attrs
    for key, value in info.items():
        g[key] = _json_text(value)
    g["code_info"] = json.dumps(info)
    g["Version"] = info["version"] if info["version"] != "0+unknown" else __version__
    g["Compiler"] = info["compiler"] if info["compiler"] != "unknown" else \
        "unknown (pyexp._build_info missing)"
    g["CompilerFlags"] = info["flags"]
    g["BuildType"] = f"{info['buildtype']} (-O{info['optimization']})"
    g["Kernels"] = "OpenMP Fortran (gfortran) via f2py, meson-python build"
    compiler = str(info["compiler"]).split(" ", 1)
    g["Code"] = _s("pyexp")
    g["Code Version"] = _s(g["Version"])
    g["Git Revision"] = _s(info["git_revision"])
    g["Git Branch"] = _s("unknown")
    g["Git Date"] = _s("unknown")
    g["Git Dirty"] = _s(_json_text(info["git_dirty"]))
    g["Compiler Name"] = _s(compiler[0])
    g["Compiler Version"] = _s(compiler[1] if len(compiler) > 1 else "unknown")
    g["CFLAGS"] = _s(info["flags"])
    g["Configuration options"] = _s(
        f"buildtype={info['buildtype']} optimization={info['optimization']} "
        f"native={_json_text(info['native'])} portable={_json_text(info['portable'])}")
    g["HDF5 library version"] = _s(h5py.version.hdf5_version)
    g["MPI library"] = _s("Non-MPI version of pyexp (OpenMP threads)")
    g["Python version"] = _s(sys.version.split()[0])
    g["numpy library version"] = _s(np.__version__)
    g["h5py library version"] = _s(h5py.__version__)


def _write_policy(f, numerics: Numerics) -> None:
    on = {"hydro": 1, "self gravity": int(bool(numerics.self_gravity)),
          "external gravity": int(any(float(c) != 0.0 for c in numerics.external_acceleration))}
    g = f.create_group("Policy")
    for name in _POLICIES:
        g.attrs[name] = _i(on.get(name, 0))


def _write_cosmology(f, t: float) -> None:
    g = f.create_group("Cosmology").attrs
    g["Cosmological run"] = _i(0)
    g["Redshift"] = _d(0.0)
    g["Scale-factor"] = _d(1.0)
    for key in ("a_beg", "a_end", "h"):
        g[key] = _d(1.0)
    g["time_beg [internal units]"] = _d(0.0)
    g["time_end [internal units]"] = _d(t)
    for key in ("Universe age [internal units]", "Lookback time [internal units]",
                "H0 [internal units]", "H [internal units]", "Hubble time [internal units]",
                "Omega_m", "Omega_r", "Omega_b", "Omega_cdm", "Omega_k", "Omega_lambda",
                "Omega_nu", "Omega_nu_0", "Omega_g", "Omega_ur", "Critical density [internal units]",
                "w_a"):
        g[key] = _d(0.0)
    g["w_0"] = _d(-1.0)
    g["w"] = _d(-1.0)


def _write_hydro_scheme(f, state: ParticleState) -> None:
    num = state.numerics
    q = float(num.kernel_support)
    g = f.create_group("HydroScheme").attrs
    g["Dimension"] = _i(3)
    g["Scheme"] = _s("Elastic-solid SPH with the Bonet & Lok (1999) corrected gradient "
                     "(Sugiura, Kobayashi & Inutsuka 2018, A&A 620, A167): Tillotson equation "
                     "of state, deviatoric stress (Hooke), plasticity, tensile fracture")
    g["Kernel function"] = _s(f"Gaussian, W = (1 / (h sqrt(pi)))^3 exp(-(r/h)^2), truncated "
                              f"(tapered to zero value and slope) at {q:g} h, renormalised")
    g["Kernel support [h]"] = _f(q)
    g["Kernel eta"] = _f(num.h_factor)
    g["Kernel target N_ngb"] = _f(4.0 / 3.0 * np.pi * (q * num.h_factor) ** 3)
    g["Kernel delta N_ngb"] = _f(0.0)
    g["Smoothing length"] = _s(f"constant (not adaptive): h = {state.h!r} m for every particle, "
                               f"h_factor = {num.h_factor:g} initial mean particle spacings")
    g["Smoothing length tolerance"] = _f(0.0)
    g["Maximal smoothing length [internal units]"] = _f(state.h)
    g["Bonet-Lok correction"] = _i(int(bool(num.bonet_lok)))
    g["Bonet-Lok maximal condition number"] = _f(num.bl_max_condition)
    g["CFL parameter"] = _f(num.c_cfl)
    g["CFL signal speed"] = _s(num.cfl_speed)
    g["CFL particles"] = _s(num.cfl_particles)
    g["Volume log(max(delta h))"] = _f(0.0)
    g["Volume max change time-step"] = _f(1.0)
    g["Max ghost iterations"] = _i(0)
    g["Equation of state"] = _s("Tillotson (1962); see the Material<k>:... entries of "
                                "/Parameters")
    g["Viscosity Model"] = _s("Monaghan (1992) artificial viscosity, alpha-beta form, "
                              "r^2 + eps h^2 in the denominator (Sugiura et al. 2018 Eq. 6)")
    for key in ("Alpha viscosity", "Alpha viscosity (min)", "Alpha viscosity (max)"):
        g[key] = _f(num.alpha_vis)
    g["Beta viscosity"] = _f(num.beta_vis)
    g["Viscosity epsilon"] = _f(num.eps_vis)
    g["Viscosity decay length [internal units]"] = _f(0.0)
    g["Thermal Conductivity Model"] = _s("No treatment")
    for key in ("Diffusion alpha", "Diffusion alpha (min)", "Diffusion alpha (max)",
                "Diffusion beta"):
        g[key] = _f(0.0)
    g["Fracture"] = _s("Grady & Kipp (1980) / Benz & Asphaug (1995) tensile damage from Weibull "
                       "flaws" if num.fracture else "off")
    g["Plasticity"] = _s("on" if num.plasticity else "off")


def _write_gravity_scheme(f, num: Numerics) -> None:
    g = f.create_group("GravityScheme").attrs
    g["Scheme"] = _s("Barnes-Hut octree with multipoles, softened by the SPH kernel "
                     "(Sugiura et al. 2018 Eq. 7)")
    g["Opening angle"] = _f(num.gravity_theta)
    g["Leaf size"] = _i(num.gravity_leaf_size)
    g["Steps per evaluation"] = _i(num.gravity_every)
    g["Sub-cycling eta"] = _f(num.gravity_eta)
    g["Sub-cycling maximal steps"] = _i(num.gravity_max_every)


def _write_subgrid_scheme(f) -> None:
    g = f.create_group("SubgridScheme")
    g.attrs["Subgrid model"] = _s("none")
    columns = g.create_group("NamedColumns")
    columns.create_dataset("DeviatoricStress",
                           data=np.array([c.encode() for c in STRESS_COMPONENTS]))


def _write_parameters(f, state: ParticleState) -> None:
    g = f.create_group("Parameters").attrs
    flat = {"InitialConditions:periodic": "0"}
    for name, value in asdict(state.numerics).items():
        flat[f"Numerics:{name}"] = _json_text(value)
    for k, material in enumerate(state.materials):
        for name, value in asdict(material).items():
            flat[f"Material{k}:{name}"] = _json_text(value)
    if isinstance(state.info, dict):
        for key, value in state.info.items():       # a section per dict, the rest in Info
            _flatten(f"{key}:" if isinstance(value, dict) and value else f"Info:{key}", value,
                     flat)
    for key, value in flat.items():
        g[key] = _s(value)
    g["json"] = json.dumps(_parameters(state))


def _write_particles(f, state: ParticleState, shift) -> np.ndarray:
    part = f.create_group("PartType0")
    values = {"x": state.x + shift, "p": _pressures(state), "material_ids": _material_ids(state),
              "particle_ids": np.arange(state.n, dtype=np.int64),
              "smoothing_lengths": np.full(state.n, state.h)}
    for name, (attr, exponents, unit, description) in _PARTICLE_DATASETS.items():
        data = values[attr] if attr in values else getattr(state, attr)
        d = part.create_dataset(name, data=data)
        _unit_attributes(d, exponents, unit, description)
    part["DeviatoricStress"].attrs["Component order"] = _s(", ".join(STRESS_COMPONENTS))
    part["Velocities"].attrs["Component order"] = _s("x, y, z")
    part["Coordinates"].attrs["Component order"] = _s("x, y, z")
    part.attrs["NumberOfParticles"] = np.array([state.n], dtype=np.int64)
    part.attrs["TotalNumberOfParticles"] = np.array([state.n], dtype=np.int64)
    part.attrs["NumberOfFields"] = _i(len(part))
    return values["x"]


def _write_cells(f, x_box: np.ndarray, box) -> None:
    """SWIFT's cell index with one top-level cell, the whole box (particles in file order)."""
    cells = f.create_group("Cells")
    meta = cells.create_group("Meta-data").attrs
    meta["dimension"] = np.ones(3, dtype=np.int32)
    meta["nr_cells"] = _i(1)
    meta["size"] = np.asarray(box, dtype=np.float64)
    cells.create_dataset("Centres", data=0.5 * np.asarray(box, dtype=np.float64).reshape(1, 3))
    n = x_box.shape[0]
    finite = x_box[np.all(np.isfinite(x_box), axis=1)]
    lo = finite.min(axis=0) if finite.shape[0] else np.zeros(3)
    hi = finite.max(axis=0) if finite.shape[0] else np.zeros(3)
    for name, data in (("Counts", np.array([n], dtype=np.int64)),
                       ("OffsetsInFile", np.array([0], dtype=np.int64)),
                       ("Files", np.array([0], dtype=np.int32)),
                       ("MinPositions", lo.reshape(1, 3)), ("MaxPositions", hi.reshape(1, 3))):
        cells.create_group(name).create_dataset("PartType0", data=data)


def _write(path, state: ParticleState, checkpoint: bool) -> None:
    """HDF5 writes through a Python file object (h5py's file-like driver), so that a full disk
    or a file-size limit raises a clean OSError naming the file, where HDF5 writing to disk
    itself crashed the process (a segmentation fault on the failed write). No copy in memory."""
    path = Path(path)
    try:
        with path.open("wb") as handle:
            _write_hdf5(handle, state, checkpoint)
    except OSError as exc:
        raise OSError(exc.errno, f"writing {path} failed: {exc.strerror}") from exc


def _write_hdf5(target, state: ParticleState, checkpoint: bool) -> None:
    box, shift = box_and_shift(state.x, state.h, state.numerics.kernel_support)
    with h5py.File(target, "w") as f:
        _write_header(f, state, box, shift)
        _write_units(f)
        _write_code(f)
        _write_policy(f, state.numerics)
        _write_cosmology(f, state.t)
        _write_hydro_scheme(f, state)
        if state.numerics.self_gravity:
            _write_gravity_scheme(f, state.numerics)
        _write_subgrid_scheme(f)
        _write_parameters(f, state)
        x_box = _write_particles(f, state, shift)
        _write_cells(f, x_box, box)
        if state.flaws is not None:
            flaws = f.create_group("Flaws")
            flaws.create_dataset("Start", data=state.flaws.start)
            flaws.create_dataset("Thresholds", data=state.flaws.thresholds).attrs["units"] = "1 (strain)"
        if checkpoint:
            from .provenance import checkpoint_attributes  # noqa: PLC0415

            cp = f.create_group("Checkpoint")
            for name in DERIVED_FIELDS + ("dmg3", "fixed", "mat", "x"):
                cp.create_dataset(name, data=getattr(state, name)).attrs["units"] = _CHECKPOINT_UNITS[name]
            for name in ("t", "steps", "h", "has_derivatives", "has_gravity", "gravity_age",
                         "gravity_elapsed"):
                cp.attrs[name] = getattr(state, name)
            cp.attrs.update(checkpoint_attributes())     # format, code_json (provenance)


def write_snapshot(path, state: ParticleState) -> None:
    """Writes a snapshot (analysis and visualisation; SWIFT format) of ``state`` to ``path``."""
    _write(path, state, checkpoint=False)


def write_checkpoint(path, state: ParticleState) -> None:
    """Writes everything needed to continue ``state`` bit for bit."""
    _write(path, state, checkpoint=True)


def _save(path, state: ParticleState, checkpoint: bool) -> Path:
    """Writes under a temporary name, then renames: a run killed while writing never leaves
    half a file under the final name, and a failed write (disk full) leaves none at all."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        _write(tmp, state, checkpoint)
    except OSError:
        tmp.unlink(missing_ok=True)       # a half-written file would hold the space it took
        raise
    os.replace(tmp, path)
    return path


def save_snapshot(path, state: ParticleState) -> Path:
    """Writes the snapshot of ``state`` to ``path`` and its XDMF side file next to it, each
    atomically."""
    path = _save(path, state, checkpoint=False)
    write_xdmf(path, state.n, state.t)
    return path


def save_checkpoint(path, state: ParticleState) -> Path:
    """Writes the checkpoint of ``state`` to ``path`` atomically."""
    return _save(path, state, checkpoint=True)


def _scalar(value):
    return np.asarray(value).reshape(-1)[0]


def _shift_of(f) -> np.ndarray:
    """Header/Shift of a snapshot (zero for files written before the shift was introduced)."""
    shift = f["Header"].attrs.get("Shift")
    return np.zeros(3) if shift is None else np.asarray(shift, dtype=np.float64).reshape(3)


def read_snapshot_arrays(path) -> dict:
    """The particle datasets of a snapshot as numpy arrays, keyed by dataset name, in SI, with
    ``Coordinates`` unshifted (the simulation's positions: exactly those of the state for a
    checkpoint, to round-off for a snapshot), plus ``Time`` (s)."""
    with h5py.File(path, "r") as f:
        out = {name: f["PartType0"][name][...] for name in f["PartType0"]}
        if "Checkpoint" in f and "x" in f["Checkpoint"]:
            out["Coordinates"] = f["Checkpoint/x"][...]
        else:
            out["Coordinates"] = out["Coordinates"] - _shift_of(f)
        out["Time"] = float(_scalar(f["Header"].attrs["Time"]))
    return out


def read_checkpoint(path) -> ParticleState:
    """The ParticleState stored by write_checkpoint."""
    from .flaws import Flaws

    with h5py.File(path, "r") as f:
        if "Checkpoint" not in f:
            raise ValueError(f"{path} is a snapshot, not a checkpoint (no /Checkpoint group)")
        params = json.loads(f["Parameters"].attrs["json"])
        materials = tuple(Material(**m) for m in params["materials"])
        num = params["numerics"]
        num["external_acceleration"] = tuple(num["external_acceleration"])
        numerics = Numerics(**{k: num[k] for k in (fl.name for fl in fields(Numerics)) if k in num})
        part, cp = f["PartType0"], f["Checkpoint"]
        flaws = None
        if "Flaws" in f:
            flaws = Flaws(start=f["Flaws/Start"][...], thresholds=f["Flaws/Thresholds"][...])
        # the exact positions (older checkpoints: unshifted Coordinates, no Header/Shift)
        x = cp["x"][...] if "x" in cp else part["Coordinates"][...] - _shift_of(f)
        state = ParticleState(x=x, v=part["Velocities"][...],
                              m=part["Masses"][...], rho=part["Densities"][...],
                              u=part["InternalEnergies"][...], h=float(cp.attrs["h"]),
                              materials=materials, s=part["DeviatoricStress"][...],
                              mat=cp["mat"][...], body=part["BodyIDs"][...], numerics=numerics,
                              flaws=flaws, dmg3=cp["dmg3"][...], fixed=cp["fixed"][...],
                              t=float(cp.attrs["t"]), steps=int(cp.attrs["steps"]),
                              has_derivatives=bool(cp.attrs["has_derivatives"]),
                              has_gravity=bool(cp.attrs["has_gravity"]),
                              gravity_age=int(cp.attrs["gravity_age"]),
                              gravity_elapsed=float(cp.attrs["gravity_elapsed"]),
                              info=params.get("info", {}))
        for name in DERIVED_FIELDS:
            getattr(state, name)[...] = cp[name][...]
    return state


# (label, dataset, XDMF AttributeType, columns, number type, precision)
_XDMF_ATTRIBUTES = (
    ("Velocity (m/s)", "Velocities", "Vector", 3, "Float", 8),
    ("Density (kg/m^3)", "Densities", "Scalar", 1, "Float", 8),
    ("Pressure (Pa)", "Pressures", "Scalar", 1, "Float", 8),
    ("Damage", "Damage", "Scalar", 1, "Float", 8),
    ("Mass (kg)", "Masses", "Scalar", 1, "Float", 8),
    ("InternalEnergy (J/kg)", "InternalEnergies", "Scalar", 1, "Float", 8),
    ("SmoothingLength (m)", "SmoothingLengths", "Scalar", 1, "Float", 8),
    ("BodyID", "BodyIDs", "Scalar", 1, "Int", 4),
    ("MaterialID", "MaterialIDs", "Scalar", 1, "Int", 4),
    ("ParticleID", "ParticleIDs", "Scalar", 1, "Int", 8),
)


def write_xdmf(h5_path, n: int, t: float) -> None:
    """Writes ``h5_path`` with the suffix ``.xdmf`` (atomically): the XDMF 3 description of the
    snapshot ``h5_path`` (``n`` particles at time ``t`` s) for ParaView / VTK and meshio: a
    temporal collection with one Polyvertex grid (connectivity: ``ParticleIDs``; geometry: the
    shifted ``Coordinates``, m; see Header/Shift) and the scalar and vector particle fields as
    attributes (their SI units in their names)."""
    h5_path = Path(h5_path)
    name = h5_path.name
    n = int(n)

    def item(dataset, columns, number_type="Float", precision=8):
        dims = f"{n}" if columns == 1 else f"{n} {columns}"
        return (f'<DataItem Dimensions="{dims}" NumberType="{number_type}" '
                f'Precision="{precision}" Format="HDF">{name}:/PartType0/{dataset}</DataItem>')

    lines = ['<?xml version="1.0" ?>',
             '<Xdmf xmlns:xi="http://www.w3.org/2001/XInclude" Version="3.0">',
             '  <Domain>',
             '    <Grid Name="TimeSeries" GridType="Collection" CollectionType="Temporal">',
             '      <Grid Name="particles" GridType="Uniform">',
             f'        <Time Value="{float(t)!r}"/>',
             f'        <Topology TopologyType="Polyvertex" NumberOfElements="{n}" '
             'NodesPerElement="1">',
             f'          {item("ParticleIDs", 1, "Int", 8)}',
             '        </Topology>',
             '        <Geometry GeometryType="XYZ">',
             f'          {item("Coordinates", 3)}',
             '        </Geometry>']
    for label, dataset, kind, columns, number_type, precision in _XDMF_ATTRIBUTES:
        lines += [f'        <Attribute Name="{label}" AttributeType="{kind}" Center="Node">',
                  f'          {item(dataset, columns, number_type, precision)}',
                  '        </Attribute>']
    lines += ['      </Grid>', '    </Grid>', '  </Domain>', '</Xdmf>', '']
    target = h5_path.with_suffix(".xdmf")
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, target)
