! OpenMP thread control for all pyotm kernels.
subroutine set_num_threads(n)
  use omp_lib, only: omp_set_num_threads
  implicit none
  integer, intent(in) :: n
  call omp_set_num_threads(n)
end subroutine set_num_threads

subroutine get_max_threads(n)
  use omp_lib, only: omp_get_max_threads
  implicit none
  integer, intent(out) :: n
  n = omp_get_max_threads()
end subroutine get_max_threads
