! Neighbour lists on cell lists: the nodal Verlet lists (pyotm/neighbours.py) and the
! epsilon-lists of eigenerosion (pyotm/erosion.py, EpsilonNeighbours), built straight into CSR
! and checked for completeness.
!
! "Targets" (nodes, or the intact material points) are binned in cubic cells of side `cell`.
! The axes are taken in the order axes(1:3) (1-based; the first is the one of smallest extent):
! cell (i, j, l) of x is floor((x(axes) - origin) / cell), 0 <= i < dims(1) etc. The occupied
! cells are sorted by (l, j, i): a "pencil" (j, l), numbered j + dims(2) l, holds the cells
! pencil_ptr(pencil + 1) + 1 : pencil_ptr(pencil + 2) (increasing i, their i in cell_i), and the
! targets of cell c are order(start(c) + 1 : start(c + 1)) (0-based target ids and offsets) with
! coordinates xs(:, start(c) + 1 : start(c + 1)), copied in that order so that a search streams
! through memory. The cells of a pencil are consecutive, so the targets of a run of cells
! i0..i1 of one pencil are one contiguous range: a ball is searched pencil by pencil, with a
! short binary search in each (pencils run along the thinnest axis). Any cell size works (the
! window of cells a ball overlaps is computed per point); pyotm.neighbours.CELL_FRACTION says
! which is used.
!
! "Within radius r" is d(1)**2 + d(2)**2 + d(3)**2 <= r * r, summed in that order, as scipy's
! cKDTree does it, so that the lists are the same sets as the cKDTree ranges they replace.
! Only the points listed in visit (0-based ids) are searched, in that order: the others get
! empty rows (count 0). Visiting them in cell order keeps consecutive searches in the same
! cells (the lists do not depend on the order). With exclude_self /= 0 the targets are the
! points themselves, and target p - 1 (0-based) is left out of row p.

! c = the smallest c in lo..hi with cell_i(c) >= i, or hi + 1 if there is none (binary search).
subroutine first_cell_from(ncell, cell_i, lo, hi, i, c)
  implicit none
  integer, intent(in) :: ncell, cell_i(ncell), lo, hi, i
  integer, intent(out) :: c
  integer :: top, mid

  c = lo
  top = hi + 1
  do while (c < top)
    mid = (c + top) / 2
    if (cell_i(mid) < i) then
      c = mid + 1
    else
      top = mid
    end if
  end do
end subroutine first_cell_from

! The targets first + 1 .. last (offsets into order and xs) of the cells i0..i1 of pencil
! (j, l); last <= first if there are none.
subroutine pencil_range(npencil, ncell, dims, pencil_ptr, cell_i, start, i0, i1, j, l, first, last)
  implicit none
  integer, intent(in) :: npencil, ncell, dims(3), pencil_ptr(npencil + 1), cell_i(ncell)
  integer, intent(in) :: start(ncell + 1), i0, i1, j, l
  integer, intent(out) :: first, last
  integer :: q, c, c_end

  q = j + dims(2) * l + 1
  call first_cell_from(ncell, cell_i, pencil_ptr(q) + 1, pencil_ptr(q + 1), i0, c)
  c_end = c
  do while (c_end <= pencil_ptr(q + 1))
    if (cell_i(c_end) > i1) exit
    c_end = c_end + 1
  end do
  first = start(c)
  last = start(c_end)
end subroutine pencil_range

! The cells lo(:)..hi(:) that the ball of radius r around x overlaps, clipped to the grid;
! empty = .true. if it overlaps none. The reach is widened by 1e-9 r plus a few ulps of the
! coordinates, so that rounding in the cell arithmetic can only add a cell, never lose one.
subroutine cell_window(x, r, axes, origin, cell, dims, lo, hi, empty)
  implicit none
  real(8), intent(in) :: x(3), r, origin(3), cell
  integer, intent(in) :: axes(3), dims(3)
  integer, intent(out) :: lo(3), hi(3)
  logical, intent(out) :: empty
  real(8) :: reach(3), rel(3)

  rel = x(axes) - origin
  reach = r * (1d0 + 1d-9) + 8d0 * epsilon(1d0) * (abs(rel) + abs(origin) + r)
  ! clipped in real arithmetic first, so that a far point cannot overflow the integers
  lo = int(max(floor(max((rel - reach) / cell, -1d0)), 0))
  hi = int(min(floor(min((rel + reach) / cell, real(dims, 8))), dims - 1))
  empty = any(lo > hi)
end subroutine cell_window

! Sort a(1:n) of distinct values in increasing order. Up to `short` values by rank: each value
! goes to 1 + the number of values below it, n^2 comparisons without a branch on the data (a
! loop the compiler vectorises), faster for a row of tens than a sort whose every comparison
! is a branch that the random order of the row mispredicts. Longer rows: Shell sort, Ciura's
! gaps.
subroutine sort_row(n, a)
  implicit none
  integer, intent(in) :: n
  integer, intent(inout) :: a(n)
  integer, parameter :: gaps(9) = [1750, 701, 301, 132, 57, 23, 10, 4, 1], short = 160
  integer :: g, gap, i, j, v, rank, copy(short)

  if (n <= short) then
    copy(1:n) = a
    do i = 1, n
      v = copy(i)
      rank = 1
      do j = 1, n
        rank = rank + merge(1, 0, copy(j) < v)
      end do
      a(rank) = v
    end do
    return
  end if

  do g = 1, 9
    gap = gaps(g)
    if (gap >= n) cycle
    do i = gap + 1, n
      v = a(i)
      j = i
      do while (j > gap)
        if (a(j - gap) <= v) exit
        a(j) = a(j - gap)
        j = j - gap
      end do
      a(j) = v
    end do
  end do
end subroutine sort_row

! counts(p) = number of targets within radius(p) of x(:, p) for the points p - 1 in visit, 0
! for the others.
subroutine count_within(m, n, nv, npencil, ncell, x, xs, order, radius, visit, exclude_self, &
                        axes, origin, cell, dims, pencil_ptr, cell_i, start, counts)
  implicit none
  integer, intent(in) :: m, n, nv, npencil, ncell, exclude_self
  real(8), intent(in) :: x(3, m), xs(3, n), radius(m), origin(3), cell
  integer, intent(in) :: order(n), visit(nv), axes(3), dims(3), pencil_ptr(npencil + 1)
  integer, intent(in) :: cell_i(ncell), start(ncell + 1)
  integer, intent(inout) :: counts(m)
  integer :: v, p, k, j, l, self, found, first, last, lo(3), hi(3)
  real(8) :: d(3), r2
  logical :: empty

  counts = 0
  !$omp parallel do schedule(dynamic, 256) &
  !$omp private(p, k, j, l, self, found, first, last, lo, hi, d, r2, empty)
  do v = 1, nv
    p = visit(v) + 1
    call cell_window(x(:, p), radius(p), axes, origin, cell, dims, lo, hi, empty)
    if (empty) cycle
    r2 = radius(p) * radius(p)
    self = -1
    if (exclude_self /= 0) self = p - 1
    found = 0
    do l = lo(3), hi(3)
      do j = lo(2), hi(2)
        call pencil_range(npencil, ncell, dims, pencil_ptr, cell_i, start, lo(1), hi(1), j, l, &
                          first, last)
        do k = first + 1, last  ! no branch on the distance (see fill_within)
          d = xs(:, k) - x(:, p)
          found = found + merge(1, 0, d(1) * d(1) + d(2) * d(2) + d(3) * d(3) <= r2) &
                        * merge(1, 0, order(k) /= self)
        end do
      end do
    end do
    counts(p) = found
  end do
  !$omp end parallel do
end subroutine count_within

! indices(indptr(p) + 1 : indptr(p + 1)) = the targets within radius(p) of x(:, p), in
! increasing order; indptr from the counts of count_within on the same arguments.
subroutine fill_within(m, n, nv, npencil, ncell, nnz, x, xs, order, radius, visit, &
                       exclude_self, axes, origin, cell, dims, pencil_ptr, cell_i, start, &
                       indptr, indices)
  implicit none
  integer, intent(in) :: m, n, nv, npencil, ncell, nnz, exclude_self
  real(8), intent(in) :: x(3, m), xs(3, n), radius(m), origin(3), cell
  integer, intent(in) :: order(n), visit(nv), axes(3), dims(3), pencil_ptr(npencil + 1)
  integer, intent(in) :: cell_i(ncell), start(ncell + 1), indptr(m + 1)
  integer, intent(inout) :: indices(nnz)
  integer, parameter :: block = 256
  integer :: v, p, k, k0, k1, j, l, self, found, length, longest, first, last, lo(3), hi(3)
  integer :: inside(block)
  real(8) :: d(3), r2
  logical :: empty
  integer, allocatable :: row(:)

  longest = 0
  do p = 1, m
    longest = max(longest, indptr(p + 1) - indptr(p))
  end do
  !$omp parallel private(v, p, k, k0, k1, j, l, self, found, length, first, last, lo, hi, d, r2, &
  !$omp&  empty, inside, row)
  allocate(row(longest + 1))
  !$omp do schedule(dynamic, 256)
  do v = 1, nv
    p = visit(v) + 1
    length = indptr(p + 1) - indptr(p)
    if (length == 0) cycle
    call cell_window(x(:, p), radius(p), axes, origin, cell, dims, lo, hi, empty)
    r2 = radius(p) * radius(p)
    self = -1
    if (exclude_self /= 0) self = p - 1
    ! Without a branch on the distance: every target of the cells is written to the next slot
    ! of the row, and the row grows only by those inside (most of the cells' targets lie
    ! outside the ball, at random, and a mispredicted branch each cost more than the distance).
    ! The row has one slot more than its count, and never grows past its count.
    found = 0
    do l = lo(3), hi(3)
      do j = lo(2), hi(2)
        call pencil_range(npencil, ncell, dims, pencil_ptr, cell_i, start, lo(1), hi(1), j, l, &
                          first, last)
        do k0 = first + 1, last, block  ! in blocks: the tests (vectorised), then the row
          k1 = min(last, k0 + block - 1)
          do k = k0, k1
            d = xs(:, k) - x(:, p)
            inside(k - k0 + 1) = merge(1, 0, d(1) * d(1) + d(2) * d(2) + d(3) * d(3) <= r2) &
                                 * merge(1, 0, order(k) /= self)
          end do
          do k = k0, k1
            row(found + 1) = order(k)
            found = min(length, found + inside(k - k0 + 1))
          end do
        end do
      end do
    end do
    indices(indptr(p) + 1:indptr(p) + found) = row(1:found)
    call sort_row(found, indices(indptr(p) + 1:indptr(p) + found))
  end do
  !$omp end do
  deallocate(row)
  !$omp end parallel
end subroutine fill_within

! missing(p) = number of targets within radius(p) of point p that are not in its list
! (indptr, indices): all targets within radius(p) (through the cell list, which holds only the
! targets that count) minus the listed ones within radius(p) that count (target_skip(q) == 0),
! both with the same arithmetic, so that a pair is judged alike in both counts; for the points
! p - 1 in visit, 0 for the others. xt(:, q) are the targets' coordinates by id (xs is xt in
! cell order).
subroutine count_missing(m, n, nt, nv, npencil, ncell, nnz, x, xs, order, xt, radius, indptr, &
                         indices, visit, target_skip, exclude_self, axes, origin, cell, dims, &
                         pencil_ptr, cell_i, start, missing)
  implicit none
  integer, intent(in) :: m, n, nt, nv, npencil, ncell, nnz, exclude_self
  real(8), intent(in) :: x(3, m), xs(3, n), xt(3, nt), radius(m), origin(3), cell
  integer, intent(in) :: order(n), indptr(m + 1), indices(nnz), visit(nv), target_skip(nt)
  integer, intent(in) :: axes(3), dims(3), pencil_ptr(npencil + 1), cell_i(ncell)
  integer, intent(in) :: start(ncell + 1)
  integer, intent(inout) :: missing(m)
  integer :: v, p, k, q
  real(8) :: d(3), r2

  call count_within(m, n, nv, npencil, ncell, x, xs, order, radius, visit, exclude_self, axes, &
                    origin, cell, dims, pencil_ptr, cell_i, start, missing)
  !$omp parallel do schedule(static) private(p, k, q, d, r2)
  do v = 1, nv
    p = visit(v) + 1
    r2 = radius(p) * radius(p)
    do k = indptr(p) + 1, indptr(p + 1)  ! no branch on the distance (see fill_within)
      q = indices(k) + 1
      d = xt(:, q) - x(:, p)
      missing(p) = missing(p) - merge(1, 0, d(1) * d(1) + d(2) * d(2) + d(3) * d(3) <= r2) &
                              * merge(1, 0, target_skip(q) == 0)
    end do
  end do
  !$omp end parallel do
end subroutine count_missing

! The transposed lists of a CSR (indptr, indices) over n targets: for target a, the entries
! entry(node_ptr(a) + 1 : node_ptr(a + 1)) (0-based) of the CSR that refer to it, in increasing
! order, and their rows entry_row. A counting sort, so serial and bitwise deterministic.
subroutine transpose_csr(m, n, nnz, indptr, indices, node_ptr, entry, entry_row)
  implicit none
  integer, intent(in) :: m, n, nnz
  integer, intent(in) :: indptr(m + 1), indices(nnz)
  integer, intent(inout) :: node_ptr(n + 1), entry(nnz), entry_row(nnz)
  integer :: p, k, a, next

  node_ptr = 0
  do k = 1, nnz
    a = indices(k) + 2
    node_ptr(a) = node_ptr(a) + 1
  end do
  do a = 2, n + 1
    node_ptr(a) = node_ptr(a) + node_ptr(a - 1)
  end do
  ! node_ptr(a) is now the offset of target a (1-based): it serves as the fill position of a and
  ! ends as the offset of a + 1, hence the shift below.
  do p = 1, m
    do k = indptr(p) + 1, indptr(p + 1)
      a = indices(k) + 1
      next = node_ptr(a) + 1
      node_ptr(a) = next
      entry(next) = k - 1
      entry_row(next) = p - 1
    end do
  end do
  do a = n + 1, 2, -1
    node_ptr(a) = node_ptr(a - 1)
  end do
  node_ptr(1) = 0
end subroutine transpose_csr

! b(p) = an upper bound of |u_t - u(p)| over the targets t (positions xt, displacements ut) that
! lie within `cell` of point p (pyotm.neighbours.local_displacement_bound): the targets are
! binned in the cells floor((xt - low) / cell) + 1 of a grid of dims cells (one empty cell of
! padding on each side, so that 0 < index < dims - 1 for every target); the box [lo, hi] of the
! displacements of each cell is formed (one serial pass), and b(p) is the distance from u(p) to
! the farthest corner of the box over the 3 x 3 x 3 cells around p's cell (p's cell clipped to
! the grid: a point farther outside has no target within `cell`); 0 if they are all empty.
subroutine displacement_bound(n, m, ncell, xt, ut, x, u, low, cell, dims, lo, hi, b)
  implicit none
  integer, intent(in) :: n, m, ncell, dims(3)
  real(8), intent(in) :: xt(3, n), ut(3, n), x(3, m), u(3, m), low(3), cell
  real(8), intent(inout) :: lo(3, ncell), hi(3, ncell), b(m)
  integer :: t, p

  lo = huge(1.0d0)
  hi = -huge(1.0d0)
  do t = 1, n
    call box_add(ncell, dims, low, cell, xt(:, t), ut(:, t), lo, hi)
  end do
  !$omp parallel do schedule(static)
  do p = 1, m
    call box_bound(ncell, dims, low, cell, lo, hi, x(:, p), u(:, p), b(p))
  end do
  !$omp end parallel do
end subroutine displacement_bound

! exceeded(1) = the number of points p with active(p) /= 0 that some target may have come
! within `cell` of since the reference by more than slack(p) (slack(1) for every point where
! ms = 1): displacements from positions, ut = xt - xt0 over the targets with tactive(t) /= 0
! and u = x - x0, and for each point the smaller of two upper bounds of |u_t - u(p)| over the
! targets now within `cell`: the global one, max_t |u_t - u_mean| + |u(p) - u_mean| (u_mean the
! targets' mean displacement, so that a body in flight costs nothing), and the local one of
! displacement_bound (the same cells and boxes); cells(n) is work. Where mb = m and
! exceeded(1) > 0, bounds(p) = the smaller of the two bounds of each point with active(p) /= 0
! (pass 4 below); otherwise bounds holds nothing to use (mb = 1: nothing per point is stored).
!
! Three parallel passes (four where bounds are asked for), each giving the same bits at any
! thread count:
! 1. over fixed chunks of `chunk` targets: each chunk's displacement sum (u_mean adds them in
!    chunk order), every target's cell (0 for one that does not count) and how many targets
!    fall in each of at most `nbin` runs of consecutive cells;
! 2. each thread takes the runs of cells that hold about its share of the targets (from those
!    counts), sets their boxes and fills them from its targets, with the largest distance from
!    the mean: min and max, exact in any order, and every box is set and filled by one thread;
! 3. over the points: how many are past the global bound; then, with the cells' boxes widened
!    where they are many (merge_neighbour_boxes), each one's local bound;
! 4. where mb = m and some point is past both: the local bound of the points within the global
!    one too (the boxes widened), so that every point has the smaller of its two.
subroutine displacement_exceeds(n, m, ncell, ms, mb, xt, xt0, tactive, x, x0, active, slack, &
                                low, cell, dims, lo, hi, cells, bounds, exceeded)
  use omp_lib, only: omp_get_num_threads, omp_get_thread_num
  implicit none
  integer, intent(in) :: n, m, ncell, ms, mb, dims(3), tactive(n), active(m)
  real(8), intent(in) :: xt(3, n), xt0(3, n), x(3, m), x0(3, m), slack(ms), low(3), cell
  real(8), intent(inout) :: lo(3, ncell), hi(3, ncell), bounds(mb)
  integer, intent(inout) :: cells(n), exceeded(1)
  integer, parameter :: chunk = 4096, nbin = 4096
  integer :: t, p, nt, count, c, nchunk, ch, width, nbins, b, me, nthread, first, last, here
  integer :: owner
  logical :: widened
  integer, allocatable :: chunk_count(:), hist(:)
  integer(8) :: before
  real(8), allocatable :: chunk_sum(:, :)
  real(8) :: mean(3), ut(3), u(3), part(3), far2, g, bound, s, gp
  logical :: record

  exceeded(1) = 0
  nchunk = (n + chunk - 1) / chunk
  width = (ncell + nbin - 1) / nbin  ! cells per run
  nbins = (ncell + width - 1) / width
  allocate(chunk_count(nchunk), chunk_sum(3, nchunk), hist(nbins))
  hist = 0
  !$omp parallel do schedule(static) private(t, ut, part, here, c) reduction(+:hist)
  do ch = 1, nchunk
    part = 0.0d0
    here = 0
    do t = (ch - 1) * chunk + 1, min(n, ch * chunk)
      if (tactive(t) == 0) then
        cells(t) = 0
        cycle
      end if
      ut = xt(:, t) - xt0(:, t)
      part = part + ut
      here = here + 1
      call target_cell(dims, low, cell, xt(:, t), c)
      cells(t) = c
      hist((c - 1) / width + 1) = hist((c - 1) / width + 1) + 1
    end do
    chunk_sum(:, ch) = part
    chunk_count(ch) = here
  end do
  !$omp end parallel do
  nt = sum(chunk_count)
  if (nt == 0) return
  mean = 0.0d0
  do ch = 1, nchunk
    mean = mean + chunk_sum(:, ch)
  end do
  mean = mean / nt
  far2 = 0.0d0
  !$omp parallel private(me, nthread, first, last, before, b, owner, t, c, ut) &
  !$omp reduction(max:far2)
  nthread = omp_get_num_threads()
  me = omp_get_thread_num()
  ! the runs whose first target (in run order) falls in this thread's share: consecutive runs,
  ! and every run belongs to one thread
  first = ncell + 1
  last = 0
  before = 0
  do b = 1, nbins
    owner = int(min(int(nthread - 1, 8), before * nthread / nt))
    if (owner == me) then
      first = min(first, (b - 1) * width + 1)
      last = max(last, min(ncell, b * width))
    end if
    before = before + hist(b)
  end do
  do c = first, last
    lo(:, c) = huge(1.0d0)
    hi(:, c) = -huge(1.0d0)
  end do
  do t = 1, n
    c = cells(t)
    if (c < first .or. c > last) cycle  ! not counted (0), or another thread's
    ut = xt(:, t) - xt0(:, t)
    lo(:, c) = min(lo(:, c), ut)
    hi(:, c) = max(hi(:, c), ut)
    far2 = max(far2, sum((ut - mean)**2))
  end do
  !$omp end parallel
  g = sqrt(far2)
  count = 0
  !$omp parallel do schedule(static) private(u) reduction(+:count)
  do p = 1, m
    if (active(p) == 0) cycle
    u = x(:, p) - x0(:, p)
    if (g + sqrt(sum((u - mean)**2)) > slack(min(p, ms))) count = count + 1
  end do
  !$omp end parallel do
  if (count == 0) return
  ! many points past the global bound for the cells: each cell's box is widened once to its
  ! 3 x 3 x 3 cells', and a point then reads one box, not 27 (the same bound, bit for bit: see
  ! merge_neighbour_boxes); the widening costs a few passes over the cells
  widened = 3 * int(count, 8) > int(ncell, 8)
  if (widened) call merge_neighbour_boxes(ncell, dims, lo, hi)
  record = mb == m
  count = 0
  !$omp parallel do schedule(dynamic, 512) private(u, bound, s, gp) reduction(+:count)
  do p = 1, m
    if (active(p) == 0) cycle
    s = slack(min(p, ms))
    u = x(:, p) - x0(:, p)
    gp = g + sqrt(sum((u - mean)**2))
    if (gp <= s) then
      if (record) bounds(p) = gp
      cycle
    end if
    if (widened) then
      call merged_box_bound(ncell, dims, low, cell, lo, hi, x(:, p), u, bound)
    else
      call box_bound(ncell, dims, low, cell, lo, hi, x(:, p), u, bound)
    end if
    if (record) bounds(p) = min(gp, bound)
    if (bound > s) count = count + 1
  end do
  !$omp end parallel do
  exceeded(1) = count
  if (.not. record .or. count == 0) return
  ! the caller checks the points by their bounds: the local one of those within the global
  if (.not. widened) call merge_neighbour_boxes(ncell, dims, lo, hi)
  !$omp parallel do schedule(dynamic, 512) private(u, bound, s, gp)
  do p = 1, m
    if (active(p) == 0) cycle
    s = slack(min(p, ms))
    u = x(:, p) - x0(:, p)
    gp = g + sqrt(sum((u - mean)**2))
    if (gp > s) cycle
    call merged_box_bound(ncell, dims, low, cell, lo, hi, x(:, p), u, bound)
    bounds(p) = min(gp, bound)
  end do
  !$omp end parallel do
end subroutine displacement_exceeds

! Widens, in place, the box of every cell of the grid (see displacement_bound) to the union of
! the boxes of its 3 x 3 x 3 cells (clipped to the grid; an empty box has lo > hi), one axis
! at a time, each in parallel. The bound of box_bound over the 27 boxes is then that of the
! one widened box, bit for bit: for lo <= hi, max(|u - lo|, |hi - u|) is max(u - lo, hi - u),
! largest at the smallest lo and the largest hi, and rounding keeps that order.
subroutine merge_neighbour_boxes(ncell, dims, lo, hi)
  implicit none
  integer, intent(in) :: ncell, dims(3)
  real(8), intent(inout) :: lo(3, ncell), hi(3, ncell)
  integer :: j, l
  !$omp parallel do collapse(2) schedule(static)
  do l = 0, dims(3) - 1
    do j = 0, dims(2) - 1  ! along x: rows of one cell
      call merge_rows(ncell, lo, hi, 1, dims(1), 1, 1 + dims(1) * (j + dims(2) * l))
    end do
  end do
  !$omp end parallel do
  !$omp parallel do schedule(static)
  do l = 0, dims(3) - 1
    call merge_rows(ncell, lo, hi, dims(1), dims(2), dims(1), 1 + dims(1) * dims(2) * l)
  end do
  !$omp end parallel do
  !$omp parallel do schedule(static)
  do j = 0, dims(2) - 1
    call merge_rows(ncell, lo, hi, dims(1), dims(3), dims(1) * dims(2), 1 + dims(1) * j)
  end do
  !$omp end parallel do
end subroutine merge_neighbour_boxes

! The boxes of `nrows` rows of `width` consecutive cells, row r starting at cell
! first + r * stride (r = 0, 1, ...), each widened in place to the union of its row's and the
! rows before and after it (see merge_neighbour_boxes).
subroutine merge_rows(ncell, lo, hi, width, nrows, stride, first)
  implicit none
  integer, intent(in) :: ncell, width, nrows, stride, first
  real(8), intent(inout) :: lo(3, ncell), hi(3, ncell)
  real(8) :: prev_lo(3, width), prev_hi(3, width), cur_lo(3, width), cur_hi(3, width)
  integer :: r, q
  prev_lo = huge(1.0d0)
  prev_hi = -huge(1.0d0)
  do r = 0, nrows - 1
    q = first + r * stride
    cur_lo = lo(:, q:q + width - 1)
    cur_hi = hi(:, q:q + width - 1)
    lo(:, q:q + width - 1) = min(prev_lo, cur_lo)
    hi(:, q:q + width - 1) = max(prev_hi, cur_hi)
    if (r < nrows - 1) then
      lo(:, q:q + width - 1) = min(lo(:, q:q + width - 1), lo(:, q + stride:q + stride + width - 1))
      hi(:, q:q + width - 1) = max(hi(:, q:q + width - 1), hi(:, q + stride:q + stride + width - 1))
    end if
    prev_lo = cur_lo
    prev_hi = cur_hi
  end do
end subroutine merge_rows

! b = the distance from u to the farthest corner of the widened box (merge_neighbour_boxes) of
! the cell of x (clipped to the grid), 0 if it is empty: box_bound's value.
subroutine merged_box_bound(ncell, dims, low, cell, lo, hi, x, u, b)
  implicit none
  integer, intent(in) :: ncell, dims(3)
  real(8), intent(in) :: low(3), cell, lo(3, ncell), hi(3, ncell), x(3), u(3)
  real(8), intent(out) :: b
  integer :: k(3), q
  real(8) :: far(3)
  k = floor(max(-1.0d0, min(dble(dims), (x - low) / cell))) + 1
  k = max(0, min(dims - 1, k))
  q = 1 + k(1) + dims(1) * (k(2) + dims(2) * k(3))
  b = 0.0d0
  if (lo(1, q) > hi(1, q)) return
  far = max(0.0d0, abs(u - lo(:, q)), abs(hi(:, q) - u))
  b = sqrt(far(1) * far(1) + far(2) * far(2) + far(3) * far(3))
end subroutine merged_box_bound

! c = the cell (1-based, into the boxes) of a target at xt (see displacement_bound).
subroutine target_cell(dims, low, cell, xt, c)
  implicit none
  integer, intent(in) :: dims(3)
  real(8), intent(in) :: low(3), cell, xt(3)
  integer, intent(out) :: c
  integer :: k(3)
  k = int(floor((xt - low) / cell)) + 1
  k = max(1, min(dims - 2, k))
  c = 1 + k(1) + dims(1) * (k(2) + dims(2) * k(3))
end subroutine target_cell

! Adds displacement ut of a target at xt to the box [lo, hi] of its cell (see displacement_bound).
subroutine box_add(ncell, dims, low, cell, xt, ut, lo, hi)
  implicit none
  integer, intent(in) :: ncell, dims(3)
  real(8), intent(in) :: low(3), cell, xt(3), ut(3)
  real(8), intent(inout) :: lo(3, ncell), hi(3, ncell)
  integer :: c
  call target_cell(dims, low, cell, xt, c)
  lo(:, c) = min(lo(:, c), ut)
  hi(:, c) = max(hi(:, c), ut)
end subroutine box_add

! b = the distance from u to the farthest corner of the boxes of the 3 x 3 x 3 cells around the
! cell of x (clipped to the grid), 0 if they are all empty (see displacement_bound).
subroutine box_bound(ncell, dims, low, cell, lo, hi, x, u, b)
  implicit none
  integer, intent(in) :: ncell, dims(3)
  real(8), intent(in) :: low(3), cell, lo(3, ncell), hi(3, ncell), x(3), u(3)
  real(8), intent(out) :: b
  integer :: k(3), di, dj, dl, q
  real(8) :: far(3)
  logical :: any_target
  k = floor(max(-1.0d0, min(dble(dims), (x - low) / cell))) + 1
  k = max(0, min(dims - 1, k))
  far = 0.0d0
  any_target = .false.
  do dl = max(0, k(3) - 1), min(dims(3) - 1, k(3) + 1)
    do dj = max(0, k(2) - 1), min(dims(2) - 1, k(2) + 1)
      do di = max(0, k(1) - 1), min(dims(1) - 1, k(1) + 1)
        q = 1 + di + dims(1) * (dj + dims(2) * dl)
        ! an empty cell, skipped: measured cheaper at `paper` than weighing every cell by
        ! whether it is empty, without a branch
        if (lo(1, q) > hi(1, q)) cycle
        far = max(far, abs(u - lo(:, q)), abs(hi(:, q) - u))
        any_target = .true.
      end do
    end do
  end do
  b = 0.0d0
  if (any_target) b = sqrt(far(1) * far(1) + far(2) * far(2) + far(3) * far(3))
end subroutine box_bound

! low, high = the corners of the box of the points x(:, p) with active(p) /= 0 (huge and -huge
! where none is), in one parallel pass.
subroutine bounding_box(n, x, active, low, high)
  implicit none
  integer, intent(in) :: n, active(n)
  real(8), intent(in) :: x(3, n)
  real(8), intent(out) :: low(3), high(3)
  integer :: p
  real(8) :: l1, l2, l3, h1, h2, h3
  l1 = huge(1d0); l2 = huge(1d0); l3 = huge(1d0)
  h1 = -huge(1d0); h2 = -huge(1d0); h3 = -huge(1d0)
  !$omp parallel do schedule(static) reduction(min:l1, l2, l3) reduction(max:h1, h2, h3)
  do p = 1, n
    if (active(p) == 0) cycle
    l1 = min(l1, x(1, p)); l2 = min(l2, x(2, p)); l3 = min(l3, x(3, p))
    h1 = max(h1, x(1, p)); h2 = max(h2, x(2, p)); h3 = max(h3, x(3, p))
  end do
  !$omp end parallel do
  low = [l1, l2, l3]
  high = [h1, h2, h3]
end subroutine bounding_box

! inside(p) = 1 where active(p) /= 0 and low <= x(:, p) <= high in every coordinate, else 0, in
! one parallel pass (the points of a rank within reach of another rank's box: PointHalo).
subroutine flagged_in_box(n, x, active, low, high, inside)
  implicit none
  integer, intent(in) :: n, active(n)
  real(8), intent(in) :: x(3, n), low(3), high(3)
  integer, intent(inout) :: inside(n)
  integer :: p
  !$omp parallel do schedule(static)
  do p = 1, n
    inside(p) = merge(1, 0, active(p) /= 0 .and. x(1, p) >= low(1) .and. x(1, p) <= high(1) &
                      .and. x(2, p) >= low(2) .and. x(2, p) <= high(2) &
                      .and. x(3, p) >= low(3) .and. x(3, p) <= high(3))
  end do
  !$omp end parallel do
end subroutine flagged_in_box
