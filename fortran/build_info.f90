! How the kernels were compiled, for a run's record (summary.json "kernel_compiler" and
! "kernel_compiler_options"): the Fortran 2008 inquiry functions of iso_fortran_env.
subroutine compiler_record(version, options)
  use iso_fortran_env, only: compiler_options, compiler_version
  implicit none
  character(len=256), intent(out) :: version
  character(len=4096), intent(out) :: options
  version = compiler_version()
  options = compiler_options()
end subroutine compiler_record
