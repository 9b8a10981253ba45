! Local maximum-entropy shape functions and gradients (Arroyo & Ortiz 2006), see docs/maxent.md.
!
! Everything is unit-free: distances are scaled by the spacing h of the point,
!   dh_a = (x - x_a) / h,   lh = lambda h,   f_a = -gamma |dh_a|^2 + lh . dh_a,
!   N_a = exp(f_a) / Z,     Z = sum_b exp(f_b)                             (A&O eq. 31)
!   r = sum_a N_a dh_a = d(log Z)/d(lh),  J = sum_a N_a dh_a (x) dh_a - r (x) r = d2(log Z)/d(lh)2
! lh minimises the convex log Z (A&O eq. 32): r = 0 is the first-order consistency constraint.
! Gradient (constant beta = gamma / h^2, A&O eq. 39): grad N_a = -N_a J^-1 (dh_a - r) / h; r = 0 at
! the solution, and keeping it makes sum_a grad N_a = 0 and sum_a x_a (x) grad N_a = I hold to
! round-off whatever the Newton residual (docs/maxent.md). It is affine in x - x_a at fixed N_a:
!   grad N_a = N_a (G (x - x_a) + g),   G = -J^-1 / h^2,   g = J^-1 r / h,
! so a point keeps G (symmetric) and g, twelve numbers, instead of three numbers a node, and the
! kernels that read gradients form them from N_a and the positions at which the functions were
! evaluated (docs/maxent.md, "Stored gradients").

! Shape functions, gradients and multipliers at m points, one OpenMP iteration per point.
! CSR row p (0-based indptr/indices) lists candidate nodes of point p; only those within the
! support radius, |x - x_a| / h <= sqrt(cutoff2) with cutoff2 = -ln(tol0) / gamma, take part and
! the others get N_a = 0, grad N_a = 0. So the result does not depend on how many extra nodes a
! (Verlet) list holds, and the sums run over the kept nodes in the order of the row.
! lam (in: warm start, out: converged) is the physical multiplier lambda [1/m]. status(p):
! 0 converged, 1 no convergence in max_iter Newton iterations, 2 line search stalled,
! 3 J singular at the solution, 4 fewer than 4 nodes within the support radius. Rows of points
! with active(p) = 0 are set to zero and skipped (status 0, no iterations). Where use_retry /= 0,
! a point whose Newton iteration fails from lam (status 1 or 2) starts it again from
! lam_retry(:, p) (an extrapolated warm start that overshot; iterations then counts both tries);
! with use_retry = 0 lam_retry is not read.
! Anisotropic supports: where use_metric /= 0 the distance of point p is measured through a
! matrix T_p, dh_a = T_p (x - x_a) / h (docs/maxent.md, "Deformed supports"): the isotropic
! functions of the coordinates y = T_p x / h, so grad_x N_a = T_p^T grad_y N_a / h, i.e.
! G = -T_p^T J^-1 T_p / h^2 and g = T_p^T J^-1 r / h, and the consistency conditions hold in x as
! in y. metric(:, :, p) holds T_p transposed (a C-ordered
! (m, 3, 3) array of the T_p, passed as its transpose); with use_metric = 0 it is not read.
! Output rows: with use_compact = 0 row p of values is row p of the candidate list
! (out_ptr = indptr, out_indices not written). With use_compact /= 0 row p is the slots
! out_ptr(p) + 1 .. out_ptr(p + 1): the kept nodes first, in the order of the candidate row,
! with their ids in out_indices, then slots of value 0 (the id of the last kept node, or of the
! first candidate) to the end of the row; a point whose kept nodes do not fit gets status 5,
! a row of zeros and lam unchanged. kept_count(p): the nodes within the support (0 where
! inactive), in either case. gmat(:, :, p) and gvec(:, p) are G and g of point p (zero where its
! row is zeros: inactive, failed or too short).
subroutine maxent_shape_functions(m, n, nnz, mm, mr, nout, ni, x, xa, h, gamma, cutoff2, indptr, &
                                  indices, active, use_metric, metric, tol, max_iter, use_retry, &
                                  lam_retry, use_compact, out_ptr, out_indices, lam, values, &
                                  gmat, gvec, kept_count, iterations, status)
  implicit none
  integer, intent(in) :: m, n, nnz, mm, mr, nout, ni, max_iter, use_metric, use_retry
  integer, intent(in) :: use_compact
  real(8), intent(in) :: x(3, m), xa(3, n), h(m), gamma, cutoff2, tol, metric(3, 3, mm)
  real(8), intent(in) :: lam_retry(3, mr)
  integer, intent(in) :: indptr(m + 1), indices(nnz), active(m), out_ptr(m + 1)
  integer, intent(inout) :: out_indices(ni), kept_count(m)
  real(8), intent(inout) :: lam(3, m), values(nout), gmat(3, 3, m), gvec(3, m)
  integer, intent(inout) :: iterations(m), status(m)
  integer :: p, k, kept, longest, first_try, q, first, count
  real(8) :: lh(3), r(3), jac(3, 3), xp(3), inv_h, radius2
  logical :: metric_given
  real(8), parameter :: identity(3, 3) = reshape([1d0, 0d0, 0d0, 0d0, 1d0, 0d0, 0d0, 0d0, 1d0], &
                                                 [3, 3])
  real(8), allocatable :: dh(:, :), prior(:), nval(:), dc(:, :), d2(:)
  integer, allocatable :: slot(:)

  metric_given = use_metric /= 0
  radius2 = cutoff2
  longest = 0
  do p = 1, m
    longest = max(longest, indptr(p + 1) - indptr(p))
  end do
  !$omp parallel private(p, k, kept, first_try, q, first, count, lh, r, jac, xp, inv_h, dh, prior, &
  !$omp&  nval, slot, dc, d2)
  allocate(dh(3, max(longest, 1)), prior(max(longest, 1)), nval(max(longest, 1)), &
           slot(max(longest, 1)), dc(3, max(longest, 1)), d2(max(longest, 1)))
  !$omp do schedule(dynamic, 64)
  do p = 1, m
    kept = 0
    iterations(p) = 0
    status(p) = 0
    kept_count(p) = 0
    gmat(:, :, p) = 0d0  ! the coefficients of a row of zeros, until the point converges
    gvec(:, p) = 0d0
    if (active(p) == 0) then  ! an inactive point gets a row of zeros
      call zero_row(p, 0)
      cycle
    end if
    ! The candidates within the support. First the scaled distances of every candidate (a loop
    ! without dependences between its iterations), then the kept ones gathered into dh without
    ! a branch on the distance: which node of a Verlet list lies outside is as good as random,
    ! and a mispredicted branch per candidate cost as much as the distances. Rows of full length
    ! start as zeros (the candidates outside keep N_a = 0, grad N_a = 0; the kept ones are
    ! written after the Newton iteration).
    first = indptr(p)
    count = indptr(p + 1) - first
    if (use_compact == 0) values(first + 1:first + count) = 0d0
    xp = x(:, p)
    inv_h = 1d0 / h(p)  ! a multiplication per coordinate: a division there cost more than the rest
    do k = 1, count
      q = indices(first + k) + 1
      dc(1, k) = (xp(1) - xa(1, q)) * inv_h
      dc(2, k) = (xp(2) - xa(2, q)) * inv_h
      dc(3, k) = (xp(3) - xa(3, q)) * inv_h
    end do
    if (metric_given) then
      do k = 1, count
        dc(:, k) = matmul(dc(:, k), metric(:, :, p))
      end do
    end if
    do k = 1, count
      d2(k) = dc(1, k) * dc(1, k) + dc(2, k) * dc(2, k) + dc(3, k) * dc(3, k)
    end do
    do k = 1, count
      dh(:, kept + 1) = dc(:, k)
      slot(kept + 1) = first + k
      kept = kept + merge(1, 0, d2(k) <= radius2)
    end do
    kept_count(p) = kept
    if (use_compact /= 0) then
      if (kept > out_ptr(p + 1) - out_ptr(p)) then  ! too short: say so, zero it, keep lam
        status(p) = 5
        call zero_row(p, 0)
        cycle
      end if
    end if
    if (kept < 4) then
      status(p) = 4
    else
      do k = 1, kept  ! the prior's exponent, the same at every Newton iterate
        prior(k) = -gamma * dot_product(dh(:, k), dh(:, k))
      end do
      lh = lam(:, p) * h(p)
      call maxent_newton(kept, dh(:, 1:kept), prior(1:kept), tol, max_iter, lh, nval(1:kept), &
                         r, jac, iterations(p), status(p))
      if (use_retry /= 0 .and. (status(p) == 1 .or. status(p) == 2)) then  ! from lam_retry
        first_try = iterations(p)
        lh = lam_retry(:, p) * h(p)
        call maxent_newton(kept, dh(:, 1:kept), prior(1:kept), tol, max_iter, lh, &
                           nval(1:kept), r, jac, iterations(p), status(p))
        iterations(p) = iterations(p) + first_try
      end if
      lam(:, p) = lh / h(p)
      if (status(p) == 0) then
        if (use_metric /= 0) then
          call maxent_gradient_coefficients(r, jac, h(p), metric(:, :, p), gmat(:, :, p), &
                                            gvec(:, p), status(p))
        else
          call maxent_gradient_coefficients(r, jac, h(p), identity, gmat(:, :, p), &
                                            gvec(:, p), status(p))
        end if
      end if
    end if
    do k = 1, kept
      q = slot(k)
      if (use_compact /= 0) then
        q = out_ptr(p) + k
        out_indices(q) = indices(slot(k))
      end if
      if (status(p) == 0) then
        values(q) = nval(k)
      else
        values(q) = 0d0
      end if
    end do
    if (use_compact /= 0) call zero_row(p, kept)
  end do
  !$omp end do
  deallocate(dh, prior, nval, slot, dc, d2)
  !$omp end parallel
contains
  ! The output slots of row p after the first `first` ones: value 0 (the id of
  ! the last kept node, or of the first candidate, or 0, in compact rows).
  subroutine zero_row(p, first)
    integer, intent(in) :: p, first
    integer :: lo, hi, pad
    if (use_compact == 0) then
      lo = indptr(p) + first + 1
      hi = indptr(p + 1)
    else
      lo = out_ptr(p) + first + 1
      hi = out_ptr(p + 1)
      if (first > 0) then
        pad = out_indices(lo - 1)
      else if (indptr(p + 1) > indptr(p)) then
        pad = indices(indptr(p) + 1)
      else
        pad = 0
      end if
      out_indices(lo:hi) = pad
    end if
    values(lo:hi) = 0d0
  end subroutine zero_row
end subroutine maxent_shape_functions

! Newton iteration on log Z for the scaled multiplier lh (A&O section 4.2), with a backtracking
! line search: a step is accepted when it satisfies Armijo's condition on log Z or reduces |r|
! (near the solution log Z is flat to round-off and only |r| can still measure progress).
subroutine maxent_newton(k, dh, prior, tol, max_iter, lh, nval, r, jac, iters, status)
  implicit none
  integer, intent(in) :: k, max_iter
  real(8), intent(in) :: dh(3, k), prior(k), tol
  real(8), intent(inout) :: lh(3)
  real(8), intent(out) :: nval(k), r(3), jac(3, 3)
  integer, intent(out) :: iters, status
  real(8), parameter :: armijo = 1.0d-4, alpha_min = 1.0d-12
  real(8) :: logz, step(3), slope, alpha, lt(3), logzt, rt(3), jact(3, 3)

  call maxent_moments(k, dh, prior, lh, nval, logz, r, jac)
  iters = 0
  status = 0
  do while (norm2(r) > tol)
    if (iters == max_iter) then
      status = 1
      return
    end if
    iters = iters + 1
    call maxent_newton_direction(jac, r, step)
    slope = dot_product(r, step)
    alpha = 1.0d0
    do
      lt = lh + alpha * step
      call maxent_moments(k, dh, prior, lt, nval, logzt, rt, jact)
      if (logzt <= logz + armijo * alpha * slope .or. norm2(rt) < norm2(r)) exit
      alpha = 0.5d0 * alpha
      if (alpha < alpha_min) then
        status = 2
        return
      end if
    end do
    lh = lt
    logz = logzt
    r = rt
    jac = jact
  end do
end subroutine maxent_newton

! N_a, log Z, r and J at the scaled multiplier lh (see the header); prior(a) = -gamma |dh_a|^2.
! The exponents are shifted by their maximum so that exp neither overflows nor underflows for
! every node at once. Only the lower triangle of J is formed (J is symmetric; the Cholesky
! solves read no other entry).
subroutine maxent_moments(k, dh, prior, lh, nval, logz, r, jac)
  implicit none
  integer, intent(in) :: k
  real(8), intent(in) :: dh(3, k), prior(k), lh(3)
  real(8), intent(out) :: nval(k), logz, r(3), jac(3, 3)
  integer :: a
  real(8) :: fmax, z, inv_z, na

  fmax = -huge(1d0)
  do a = 1, k
    nval(a) = prior(a) + (lh(1) * dh(1, a) + lh(2) * dh(2, a) + lh(3) * dh(3, a))
    fmax = max(fmax, nval(a))
  end do
  z = 0.0d0
  do a = 1, k
    nval(a) = exp(nval(a) - fmax)
    z = z + nval(a)
  end do
  logz = fmax + log(z)
  r = 0.0d0
  jac = 0.0d0
  inv_z = 1d0 / z  ! one division a point, not one a node
  do a = 1, k
    na = nval(a) * inv_z
    nval(a) = na
    r(1) = r(1) + na * dh(1, a)
    r(2) = r(2) + na * dh(2, a)
    r(3) = r(3) + na * dh(3, a)
    jac(1, 1) = jac(1, 1) + (na * dh(1, a)) * dh(1, a)
    jac(2, 1) = jac(2, 1) + (na * dh(1, a)) * dh(2, a)
    jac(3, 1) = jac(3, 1) + (na * dh(1, a)) * dh(3, a)
    jac(2, 2) = jac(2, 2) + (na * dh(2, a)) * dh(2, a)
    jac(3, 2) = jac(3, 2) + (na * dh(2, a)) * dh(3, a)
    jac(3, 3) = jac(3, 3) + (na * dh(3, a)) * dh(3, a)
  end do
  jac(1, 1) = jac(1, 1) - r(1) * r(1)
  jac(2, 1) = jac(2, 1) - r(1) * r(2)
  jac(3, 1) = jac(3, 1) - r(1) * r(3)
  jac(2, 2) = jac(2, 2) - r(2) * r(2)
  jac(3, 2) = jac(3, 2) - r(2) * r(3)
  jac(3, 3) = jac(3, 3) - r(3) * r(3)
end subroutine maxent_moments

! Newton step: J step = -r. Where J is numerically singular (a Cholesky pivot below 1e-14 of its
! diagonal entry) the damped system (J + mu I) step = -r is solved instead, mu = 1e-8 tr J
! (Levenberg), and the step length is capped, so that the line search always gets a descent step.
subroutine maxent_newton_direction(jac, r, step)
  implicit none
  real(8), intent(in) :: jac(3, 3), r(3)
  real(8), intent(out) :: step(3)
  real(8), parameter :: step_max = 10.0d0
  real(8) :: damped(3, 3), mu
  logical :: ok
  integer :: i

  call maxent_cholesky_solve(jac, -r, step, ok)
  if (.not. ok) then
    mu = 1.0d-8 * (jac(1, 1) + jac(2, 2) + jac(3, 3)) + tiny(1.0d0)
    damped = jac
    do i = 1, 3
      damped(i, i) = damped(i, i) + mu
    end do
    call maxent_cholesky_solve(damped, -r, step, ok)
    if (.not. ok) step = -r
  end if
  if (norm2(step) > step_max) step = step * (step_max / norm2(step))
end subroutine maxent_newton_direction

! Solves a x = b for a symmetric positive-definite 3x3 a by Cholesky factorisation; ok is false
! (and x undefined) when a pivot falls below 1e-14 of its diagonal entry.
subroutine maxent_cholesky_solve(a, b, x, ok)
  implicit none
  real(8), intent(in) :: a(3, 3), b(3)
  real(8), intent(out) :: x(3)
  logical, intent(out) :: ok
  real(8), parameter :: pivot_min = 1.0d-14
  real(8) :: l(3, 3), d
  integer :: i, j

  ok = .false.
  x = 0.0d0
  l = 0.0d0
  do j = 1, 3
    d = a(j, j) - dot_product(l(j, 1:j - 1), l(j, 1:j - 1))
    if (.not. (d > pivot_min * a(j, j))) return
    l(j, j) = sqrt(d)
    do i = j + 1, 3
      l(i, j) = (a(i, j) - dot_product(l(i, 1:j - 1), l(j, 1:j - 1))) / l(j, j)
    end do
  end do
  do i = 1, 3
    x(i) = (b(i) - dot_product(l(i, 1:i - 1), x(1:i - 1))) / l(i, i)
  end do
  do i = 3, 1, -1
    x(i) = (x(i) - dot_product(l(i + 1:3, i), x(i + 1:3))) / l(i, i)
  end do
  ok = .true.
end subroutine maxent_cholesky_solve

! The coefficients of grad N_a = N_a (gmat (x - x_a) + gvec) (A&O eq. 39, beta constant): with
! tt = T^T (the identity for an isotropic support), gmat = -T^T J^-1 T / h^2, made exactly
! symmetric, and gvec = T^T J^-1 r / h; status = 3 (and both unset) where J is singular.
subroutine maxent_gradient_coefficients(r, jac, h, tt, gmat, gvec, status)
  implicit none
  real(8), intent(in) :: r(3), jac(3, 3), h, tt(3, 3)
  real(8), intent(inout) :: gmat(3, 3), gvec(3)
  integer, intent(inout) :: status
  real(8) :: jinv(3, 3), e(3), a(3, 3)
  logical :: ok
  integer :: i

  do i = 1, 3
    e = 0.0d0
    e(i) = 1.0d0
    call maxent_cholesky_solve(jac, e, jinv(:, i), ok)
    if (.not. ok) then
      status = 3
      return
    end if
  end do
  a = matmul(tt, matmul(jinv, transpose(tt)))
  gmat = -(0.5d0 / h**2) * (a + transpose(a))
  gvec = matmul(tt, matmul(jinv, r)) / h
end subroutine maxent_gradient_coefficients

! Warm start of the next max-ent update (the solver's _warm_start), one pass per point:
! lam0 = w(1) lam_last + w(2) lam_past(:, 1) + ... + w(nw) lam_past(:, nw - 1), summed in that
! order, or lam_last where keep(p) /= 0 (points the update skips keep their multipliers); then
! the history moves on one place: lam_past(:, i + 1) <- lam_past(:, i), lam_past(:, 1) <- lam_last.
! nw - 1 <= npast past multipliers enter (nw = 1: lam0 = w(1) lam_last).
subroutine maxent_extrapolate(m, npast, nw, lam_last, weights, keep, lam_past, lam0)
  implicit none
  integer, intent(in) :: m, npast, nw
  real(8), intent(in) :: lam_last(3, m), weights(nw)
  integer, intent(in) :: keep(m)
  real(8), intent(inout) :: lam_past(3, npast, m), lam0(3, m)
  integer :: p, i
  real(8) :: l(3)
  !$omp parallel do private(p, i, l) schedule(static)
  do p = 1, m
    if (keep(p) /= 0) then
      l = lam_last(:, p)
    else
      l = lam_last(:, p) * weights(1)
      do i = 2, nw
        l = l + weights(i) * lam_past(:, i - 1, p)
      end do
    end if
    lam0(:, p) = l
    do i = npast, 2, -1
      lam_past(:, i, p) = lam_past(:, i - 1, p)
    end do
    if (npast > 0) lam_past(:, 1, p) = lam_last(:, p)
  end do
  !$omp end parallel do
end subroutine maxent_extrapolate
