"""Writes paper_derivatives.npz beside this file: the derivatives of the default stress force
(Numerics.stress_force = "paper") on the random cube of pyexp.verification, and its velocity
gradient, as computed by the build that imports here, with that build's compiler, flags and CPU.

tests/test_sph.py::test_paper_stress_force_is_bit_for_bit_the_code_before_the_option checks the
current build against it, bit for bit, where the build (compiler, flags, CPU) is the same. It was
made with the code before Numerics.stress_force existed (pyexp 0.3.0, commit c05f921):
    python tests/data/make_paper_reference.py     (with that checkout's interpreter)
"""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from pyexp import provenance, sph, verification


#: the derivatives compared (gradv, the velocity gradient, besides)
FIELDS = ("acc", "drho", "du", "ds")


def cpu_model() -> str:
    """The CPU's model name and a digest of its feature flags (what -march=native reads)."""
    model, flags = "unknown", ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == "unknown":
                model = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = " ".join(sorted(value.split()))
    except OSError:
        pass
    return f"{model}; flags sha256 {hashlib.sha256(flags.encode()).hexdigest()[:16]}"


def build_signature() -> dict:
    """What decides the bits of a result besides the sources: compiler, flags, build kind and
    (for -march=native) the CPU."""
    info = provenance.code_info()
    return {"compiler": info["compiler"], "flags": info["flags"], "optimization": info["optimization"],
            "native": info["native"], "portable": info["portable"], "cpu": cpu_model()}


def evaluate() -> dict:
    """The fields of the default stress force's derivatives on the random cube (non-uniform
    density, anisotropic stress) and its corrected velocity gradient."""
    state = verification.random_cube()
    sph.derivatives(state)
    out = {field: getattr(state, field).copy() for field in FIELDS}
    out["gradv"] = sph.velocity_gradient(verification.random_cube())[0]
    return out


def write(default_name: str, arrays_of) -> None:
    """Saves arrays_of() with this build's signature and code to argv[1], or to default_name
    beside this file."""
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name(default_name)
    meta = {"build": build_signature(), "code": provenance.code_info()}
    np.savez(path, meta=json.dumps(meta), **arrays_of())
    print(path, json.dumps(meta["build"]))


if __name__ == "__main__":
    write("paper_derivatives.npz", evaluate)
