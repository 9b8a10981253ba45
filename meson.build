project('pyotm', 'c', 'fortran',
  version: '0.1.0',
  meson_version: '>=1.1.0',
  default_options: ['buildtype=release', 'b_ndebug=if-release'],
)

py = import('python').find_installation(pure: false)
py_dep = py.dependency()
omp_dep = dependency('openmp')

incdir_numpy = run_command(py, ['-c', 'import numpy; print(numpy.get_include())'],
  check: true).stdout().strip()
incdir_f2py = run_command(py, ['-c', 'import numpy.f2py; print(numpy.f2py.get_include())'],
  check: true).stdout().strip()
inc_np = include_directories(incdir_numpy, incdir_f2py)

# Every copy f2py makes of an array argument is printed on stderr: the kernels are meant to be
# called without any (see fortran/README.md and tests/test_no_copies.py).
add_project_arguments('-DF2PY_REPORT_ON_ARRAY_COPY=1', '-DNPY_NO_DEPRECATED_API=NPY_1_7_API_VERSION',
  language: 'c')
add_project_arguments('-fno-math-errno', language: 'fortran')

# One kernel source per responsibility; they are wrapped together into pyotm._kernels.
kernel_sources = files(
  'fortran/threads.f90',
  'fortran/build_info.f90',
  'fortran/assembly.f90',
  'fortran/elastic.f90',
  'fortran/maxent.f90',
  'fortran/neighbours.f90',
  'fortran/erosion.f90',
  'fortran/csr.f90',
  'fortran/tensor_utils.f90',
  'fortran/viscoplastic.f90',
  'fortran/j2_linear.f90',
)

kernels_wrapper = custom_target('_kernelsmodule',
  input: kernel_sources,
  output: ['_kernelsmodule.c', '_kernels-f2pywrappers.f'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_kernels', '--lower', '--build-dir', '@OUTDIR@'],
)

py.extension_module('_kernels',
  kernel_sources, kernels_wrapper, incdir_f2py / 'fortranobject.c',
  include_directories: inc_np,
  dependencies: [py_dep, omp_dep],
  link_language: 'fortran',
  install: true,
  subdir: 'pyotm',
)

subdir('pyotm')
