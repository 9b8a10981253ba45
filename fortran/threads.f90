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

subroutine get_affinity_policy(policy)
  ! The thread affinity policy of the next parallel region (OpenMP's omp_proc_bind_kind:
  ! 0 false, 1 true, 2 master/primary, 3 close, 4 spread).
  use omp_lib, only: omp_get_proc_bind
  implicit none
  integer, intent(out) :: policy
  policy = int(omp_get_proc_bind())
end subroutine get_affinity_policy
