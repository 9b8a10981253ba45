! Bookkeeping on the CSR lists of the material points (pyotm/solver.py, pyotm/erosion.py):
! the max-ent supports (the entries with N_a /= 0), the failed points connected to no live node,
! and the nodal kinetic energy that discarded points take off the nodes.

! (out_ptr, out_indices) = the entries of (indptr, indices) whose value is not 0, row by row in
! their order. out_indices must hold nnz entries; out_ptr(m + 1) is the number kept.
subroutine nonzero_entries(m, nnz, indptr, indices, values, out_ptr, out_indices)
  implicit none
  integer, intent(in) :: m, nnz
  integer, intent(in) :: indptr(m + 1), indices(nnz)
  real(8), intent(in) :: values(nnz)
  integer, intent(inout) :: out_ptr(m + 1), out_indices(nnz)
  integer :: p, k, next

  !$omp parallel do schedule(static) private(k, next)
  do p = 1, m
    next = 0
    do k = indptr(p) + 1, indptr(p + 1)
      if (values(k) /= 0d0) next = next + 1
    end do
    out_ptr(p + 1) = next
  end do
  !$omp end parallel do
  out_ptr(1) = 0
  do p = 1, m
    out_ptr(p + 1) = out_ptr(p + 1) + out_ptr(p)
  end do
  !$omp parallel do schedule(static) private(k, next)
  do p = 1, m
    next = out_ptr(p)
    do k = indptr(p) + 1, indptr(p + 1)
      if (values(k) /= 0d0) then
        next = next + 1
        out_indices(next) = indices(k)
      end if
    end do
  end do
  !$omp end parallel do
end subroutine nonzero_entries

! live(a) = 1 where node a (0-based indices) has a non-zero entry (any entry where has_values
! is 0) in the row of an intact point (failed(p) == 0), else 0.
subroutine live_nodes(m, n, nnz, nv, indptr, indices, values, has_values, failed, live)
  implicit none
  integer, intent(in) :: m, n, nnz, nv, has_values
  integer, intent(in) :: indptr(m + 1), indices(nnz), failed(m)
  real(8), intent(in) :: values(nv)
  integer, intent(inout) :: live(n)
  integer :: p, k

  live = 0
  do p = 1, m  ! serial: threads would race on live (benignly, but a race all the same)
    if (failed(p) /= 0) cycle
    do k = indptr(p) + 1, indptr(p + 1)
      if (has_values /= 0) then
        if (values(k) == 0d0) cycle
      end if
      live(indices(k) + 1) = 1
    end do
  end do
end subroutine live_nodes

! intact(a) -= 1 for each non-zero entry (node a, 0-based) of the rows (0-based) given: the
! count of intact points on each node of nodal_mass_and_force (fortran/assembly.f90) made that
! of the points still intact after the failure of those rows' points (serial: few rows a step;
! the counts are whole numbers, exact in real(8)).
subroutine remove_from_count(m, n, nnz, nrows, indptr, indices, values, rows, intact)
  implicit none
  integer, intent(in) :: m, n, nnz, nrows
  integer, intent(in) :: indptr(m + 1), indices(nnz), rows(nrows)
  real(8), intent(in) :: values(nnz)
  real(8), intent(inout) :: intact(n)
  integer :: i, k, p
  do i = 1, nrows
    p = rows(i) + 1
    do k = indptr(p) + 1, indptr(p + 1)
      if (values(k) /= 0d0) intact(indices(k) + 1) = intact(indices(k) + 1) - 1d0
    end do
  end do
end subroutine remove_from_count

! live(a) = 1 if node a lies in the list of an intact point (failed(p) == 0), else 0;
! unconnected(p) = 1 if p has failed and no node of its list is live, else 0. With
! has_values /= 0 only the entries whose value is not 0 count (values(nv), nv = nnz: the max-ent
! supports of the shape-function CSR, without the Verlet list's extra candidates); otherwise
! every entry counts and values is not read (nv = 1 will do).
subroutine unconnected_failed_points(m, n, nnz, nv, indptr, indices, values, has_values, failed, &
                                     live_given, live, unconnected)
  implicit none
  integer, intent(in) :: m, n, nnz, nv, has_values, live_given
  integer, intent(in) :: indptr(m + 1), indices(nnz), failed(m)
  real(8), intent(in) :: values(nv)
  integer, intent(inout) :: live(n), unconnected(m)
  integer :: p, k

  ! live_given /= 0: live holds the live nodes already (counted by nodal_mass_and_force in one
  ! process; those of every rank of a distributed run, live_nodes on each and or'ed);
  ! otherwise they are found here from these rows
  if (live_given == 0) call live_nodes(m, n, nnz, nv, indptr, indices, values, has_values, &
                                       failed, live)
  !$omp parallel do schedule(static) private(k)
  do p = 1, m
    unconnected(p) = 0
    if (failed(p) == 0) cycle
    unconnected(p) = 1
    do k = indptr(p) + 1, indptr(p + 1)
      if (has_values /= 0) then
        if (values(k) == 0d0) cycle
      end if
      if (live(indices(k) + 1) /= 0) then
        unconnected(p) = 0
        exit
      end if
    end do
  end do
  !$omp end parallel do
end subroutine unconnected_failed_points

! lumped(i) = sum_k values(k) |v_a|^2 over the entries k (node a) of row rows(i) (0-based),
! summed in row order: the nodal kinetic energy per unit mass that point rows(i) lumps.
subroutine lumped_speed_squared(m, n, nnz, nrows, indptr, indices, values, speed2, rows, lumped)
  implicit none
  integer, intent(in) :: m, n, nnz, nrows
  integer, intent(in) :: indptr(m + 1), indices(nnz), rows(nrows)
  real(8), intent(in) :: values(nnz), speed2(n)
  real(8), intent(inout) :: lumped(nrows)
  integer :: i, k, p
  real(8) :: s

  !$omp parallel do schedule(static) private(k, p, s)
  do i = 1, nrows
    p = rows(i) + 1
    s = 0d0
    do k = indptr(p) + 1, indptr(p + 1)
      s = s + values(k) * speed2(indices(k) + 1)
    end do
    lumped(i) = s
  end do
  !$omp end parallel do
end subroutine lumped_speed_squared

! lo, hi = the smallest and largest of indices(1:nnz) (huge(0) and -huge(0) where nnz = 0): the
! range check of a CSR list in one parallel pass.
subroutine index_range(nnz, indices, lo, hi)
  implicit none
  integer, intent(in) :: nnz, indices(nnz)
  integer, intent(out) :: lo, hi
  integer :: k
  lo = huge(0)
  hi = -huge(0)
  !$omp parallel do schedule(static) reduction(min:lo) reduction(max:hi)
  do k = 1, nnz
    lo = min(lo, indices(k))
    hi = max(hi, indices(k))
  end do
  !$omp end parallel do
end subroutine index_range

! (out_ptr, out_indices) = the rows of (indptr, indices) with the rows listed in `rows` (0-based,
! increasing) replaced by the rows of (new_ptr, new_indices), the k-th listed row by the k-th
! new row: the nodal lists of the points whose rows an exact check found incomplete, rebuilt
! alone and spliced into the kept lists. out_ptr(m + 1) = nnz - (the replaced rows' entries) +
! nnz_new; out_indices must hold that many (at least 1).
subroutine splice_rows(m, nnz, k, nnz_new, nout, indptr, indices, rows, new_ptr, new_indices, &
                       out_ptr, out_indices)
  implicit none
  integer, intent(in) :: m, nnz, k, nnz_new, nout
  integer, intent(in) :: indptr(m + 1), indices(nnz), rows(k), new_ptr(k + 1)
  integer, intent(in) :: new_indices(nnz_new)
  integer, intent(inout) :: out_ptr(m + 1), out_indices(nout)
  integer :: p, j, first, count
  integer, allocatable :: source(:)

  allocate(source(m))
  source = 0  ! 0: the old row; j > 0: the j-th new row
  do j = 1, k
    source(rows(j) + 1) = j
  end do
  out_ptr(1) = 0
  do p = 1, m
    if (source(p) == 0) then
      out_ptr(p + 1) = out_ptr(p) + indptr(p + 1) - indptr(p)
    else
      out_ptr(p + 1) = out_ptr(p) + new_ptr(source(p) + 1) - new_ptr(source(p))
    end if
  end do
  !$omp parallel do schedule(static) private(j, first, count)
  do p = 1, m
    j = source(p)
    count = out_ptr(p + 1) - out_ptr(p)
    if (j == 0) then
      first = indptr(p)
      out_indices(out_ptr(p) + 1:out_ptr(p) + count) = indices(first + 1:first + count)
    else
      first = new_ptr(j)
      out_indices(out_ptr(p) + 1:out_ptr(p) + count) = new_indices(first + 1:first + count)
    end if
  end do
  !$omp end parallel do
  deallocate(source)
end subroutine splice_rows
