"""pyexp: SPH simulations of planetesimal collisions and the shapes of their remnants.

Reference study: Sugiura, Kobayashi & Inutsuka 2018, A&A 620, A167.
Importing the package is cheap; the compiled kernels (`pyexp._kernels`) are loaded only
by the modules that need them. The version is written once, in meson.build; the build records
it, with the git revision, in `pyexp._build_info` (see `pyexp.provenance`).
"""

try:
    from ._build_info import VERSION as __version__
except ImportError:                      # a source tree that was never built
    __version__ = "0+unknown"
