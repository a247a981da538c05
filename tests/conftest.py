"""Shared fixtures. Floating-point errors in numpy (overflow, invalid, division by zero) are
raised, not ignored, in every test; underflow to zero is benign and allowed."""

import os

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    with np.errstate(all="raise", under="ignore"):
        yield


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """A fresh cache of relaxed spheres ($PYEXP_CACHE) for one test module."""
    path = tmp_path_factory.mktemp("ic-cache")
    old = os.environ.get("PYEXP_CACHE")
    os.environ["PYEXP_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("PYEXP_CACHE", None)
    else:
        os.environ["PYEXP_CACHE"] = old
