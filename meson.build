project('pyexp', ['c', 'fortran'],
  version : '0.3.0',     # the one place the version is written (pyproject.toml reads it)
  meson_version : '>= 1.1.0',
  default_options : ['buildtype=release', 'b_ndebug=if-release', 'warning_level=1'])

# Fortran kernels of pyexp, compiled with gfortran and OpenMP and wrapped by f2py into
# pyexp._kernels. Only fortran/api.f90 is seen by f2py; the other modules are linked behind it.

py = import('python').find_installation(pure : false)
py_dep = py.dependency()
omp_dep = dependency('openmp')
# GSL (Debian's libgsl-dev; the Makefile installs it): Gauss-Legendre rules of the impact-speed
# integrals (fortran/impact_speeds.f90)
gsl_dep = dependency('gsl')

incdir_numpy = run_command(py,
  ['-c', 'import numpy; print(numpy.get_include())'], check : true).stdout().strip()
incdir_f2py = run_command(py,
  ['-c', 'import numpy.f2py; print(numpy.f2py.get_include())'], check : true).stdout().strip()
# compile arguments rather than include_directories(): the numpy headers may live inside the
# source tree (the project's .venv), which include_directories() refuses
np_dep = declare_dependency(compile_args : ['-I' + incdir_numpy, '-I' + incdir_f2py])

fc = meson.get_compiler('fortran')
fortran_flags = ['-fno-strict-aliasing']
if get_option('native') and get_option('portable')
  error('-Dnative=true and -Dportable=true contradict each other: a portable build has no -march=native')
endif
if get_option('native')
  # fast, non-portable (wheels keep the portable default)
  fortran_flags += ['-march=native']
  if get_option('vector_width') != 'compiler'
    # gfortran tunes -march=native on this project's Xeon for 256-bit vectors; the pair loop
    # runs 1.11 times faster with 512-bit ones (docs/performance.md). Ignored by CPUs without
    # AVX-512. On CPUs that slow their clock for 512-bit code, -Dvector_width=256 may be faster.
    fortran_flags += ['-mprefer-vector-width=' + get_option('vector_width')]
  endif
endif
if get_option('portable')
  # the same bits on every machine of one kind: no fused multiply-adds formed by the compiler
  # (gfortran's default for GNU dialects is -ffp-contract=fast)
  fortran_flags += ['-ffp-contract=off']
endif
if get_option('vectorization_report')
  # the loops gfortran vectorised, printed during the build (docs/performance.md)
  fortran_flags += ['-fopt-info-vec-optimized']
endif
if get_option('report_array_copies')
  # f2py prints a message for every array it has to copy; tests fail on such a message
  add_project_arguments('-DF2PY_REPORT_ON_ARRAY_COPY=1', language : 'c')
endif
add_project_arguments(fc.get_supported_arguments(fortran_flags), language : 'fortran')

# pyexp/_build_info.py: the version, the git revision (and whether the tree had uncommitted
# changes), compiler, flags and build options. Regenerated at every build (a commit changes the
# revision without touching a source), rewritten only when its content changes
# (pyexp/_write_build_info.py; not installed).
build_info_py = custom_target('_build_info.py',
  input : 'pyexp/_build_info.py.in',
  output : '_build_info.py',
  command : [py, files('pyexp/_write_build_info.py'), '@INPUT@', '@OUTPUT@', meson.project_source_root(),
             'VERSION=' + meson.project_version(),
             'FORTRAN_COMPILER=' + fc.get_id() + ' ' + fc.version(),
             'FORTRAN_FLAGS=' + ' '.join(fc.get_supported_arguments(fortran_flags) + ['-fopenmp']),
             'BUILDTYPE=' + get_option('buildtype'),
             'OPTIMIZATION=' + get_option('optimization'),
             'NATIVE=' + (get_option('native') ? 'True' : 'False'),
             'PORTABLE=' + (get_option('portable') ? 'True' : 'False')],
  build_always_stale : true,
  build_by_default : true,
  install : true,
  install_dir : py.get_install_dir() / 'pyexp')

fortran_sources = files(
  'fortran/kinds.f90',
  'fortran/constants.f90',
  'fortran/errors.f90',
  'fortran/timers.f90',
  'fortran/kernel.f90',
  'fortran/eos_tillotson.f90',
  'fortran/neighbours.f90',
  'fortran/sph_solid.f90',
  'fortran/damage.f90',
  'fortran/plasticity.f90',
  'fortran/gravity_tree.f90',
  'fortran/integrator.f90',
  'fortran/relaxation.f90',
  'fortran/impact_speeds.f90',
  'fortran/api.f90',
)

kernels_source = custom_target('_kernelsmodule.c',
  input : ['fortran/api.f90', 'fortran/f2cmap'],
  output : ['_kernelsmodule.c', '_kernels-f2pywrappers2.f90'],
  command : [py, '-m', 'numpy.f2py', '@INPUT0@', '-m', '_kernels', '--lower',
             '--f2cmap', '@INPUT1@', '--build-dir', '@OUTDIR@'])

py.extension_module('_kernels',
  [fortran_sources, kernels_source, incdir_f2py / 'fortranobject.c'],
  dependencies : [py_dep, np_dep, omp_dep, gsl_dep],
  link_language : 'fortran',
  install : true,
  subdir : 'pyexp')

py.install_sources(
  'pyexp/__init__.py',
  'pyexp/__main__.py',
  'pyexp/materials.py',
  'pyexp/eos.py',
  'pyexp/state.py',
  'pyexp/sph.py',
  'pyexp/gravity.py',
  'pyexp/constants.py',
  'pyexp/energetics.py',
  'pyexp/qstar.py',
  'pyexp/orbits.py',
  'pyexp/atlas.py',
  'pyexp/velocities.py',
  'pyexp/odds.py',
  'pyexp/flaws.py',
  'pyexp/snapshots.py',
  'pyexp/lattice.py',
  'pyexp/bench.py',
  'pyexp/memory.py',
  'pyexp/cli.py',
  'pyexp/remnants.py',
  'pyexp/ic.py',
  'pyexp/config.py',
  'pyexp/archive.py',
  'pyexp/catalogue.py',
  'pyexp/simulation.py',
  'pyexp/plots.py',
  'pyexp/sweep.py',
  'pyexp/observed.py',
  'pyexp/provenance.py',
  'pyexp/schedule.py',
  'pyexp/rundir.py',
  'pyexp/early_stop.py',
  'pyexp/late_phase.py',
  subdir : 'pyexp')

py.install_sources(
  'pyexp/verification/__init__.py',
  'pyexp/verification/problems.py',
  'pyexp/verification/studies.py',
  'pyexp/verification/registry.py',
  'pyexp/verification/report.py',
  subdir : 'pyexp/verification')

# The derived observed-shape table travels with the package, so `pyexp plot compare`
# and `pyexp observed stats` work from any folder (catalog/README.md says how it is built).
py.install_sources('catalog/observed_shapes.csv', subdir : 'pyexp/data')
# the first atlas's table, the default of `pyexp odds` from any folder until the converged one is complete
py.install_sources('analysis/atlas/first-atlas-2000/atlas.csv', subdir : 'pyexp/data/first-atlas-2000')
