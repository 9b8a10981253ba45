! Nodal mass, nodal forces and material-point kinematics of the OTM step (paper Algorithm 1,
! lines 1 and 4-5). Array conventions: fortran/README.md.
! The max-ent gradients are not stored: each is formed where it is read from the point's
! coefficients (fortran/maxent.f90), grad N_a(x_p) = N_a (gmat_p (xs_p - xs_a) + gvec_p), with
! xs_p, xs_a the positions at which the functions were evaluated (x_shape_points, x_shape_nodes).

! Lumped nodal mass m_a = sum_p m_p N_a(x_p) and internal force f_a = -sum_p V_p sigma_p grad N_a(x_p)
! (Algorithm 1, line 1), the force as -N_a (S_p (xs_p - xs_a) + s_p) with S_p = V_p sigma_p
! gmat_p and s_p = V_p sigma_p gvec_p formed once a point. Scattered point by point (the CSR
! rows are read in storage order) into nchunk partial sums, one per contiguous range of
! material points, which are then added node by node in chunk order. A chunk is one OpenMP
! iteration and owns its slab work(:, :, c), so the scatter is race-free, and the sums depend
! on nchunk but not on the thread count.
! work(1, a, c) is the mass, work(2:4, a, c) the force of chunk c at node a, work(5, a, c) the
! number of its intact points (force_weight /= 0) with N_a /= 0 at them: summed, intact(a) is
! what the discard test needs of the nodes (a node is live where intact(a) > 0), counted in the
! pass that reads every entry anyway instead of a serial pass of its own (solver.Simulation.fail).
subroutine nodal_mass_and_force(n, m, nnz, nchunk, indptr, indices, values, gmat, gvec, &
                                x_shape_points, x_shape_nodes, mass_weight, force_weight, stress, &
                                work, nodal_mass, force, intact)
  implicit none
  integer, intent(in) :: n, m, nnz, nchunk
  integer, intent(in) :: indptr(m + 1), indices(nnz)
  real(8), intent(in) :: values(nnz), gmat(3, 3, m), gvec(3, m)
  real(8), intent(in) :: x_shape_points(3, m), x_shape_nodes(3, n)
  real(8), intent(in) :: mass_weight(m)     ! m_p, zero for discarded points
  real(8), intent(in) :: force_weight(m)    ! V_p, zero for failed points
  real(8), intent(in) :: stress(3, 3, m)    ! symmetric, so the transpose convention is moot
  real(8), intent(inout) :: work(5, n, nchunk), nodal_mass(n), force(3, n), intact(n)
  integer :: a, c, k, p, lo, hi
  real(8) :: sg(3, 3), sv(3), xp(3), d(3), mp, vp, one
  !$omp parallel do private(a, c, k, p, lo, hi, sg, sv, xp, d, mp, vp, one) schedule(static)
  do c = 1, nchunk
    work(:, :, c) = 0d0
    lo = int((int(c - 1, 8) * m) / nchunk) + 1
    hi = int((int(c, 8) * m) / nchunk)
    do p = lo, hi
      mp = mass_weight(p)
      vp = force_weight(p)
      one = merge(1d0, 0d0, vp /= 0d0)  ! an intact point counts on its nodes
      sg = vp * matmul(stress(:, :, p), gmat(:, :, p))
      sv = vp * matmul(stress(:, :, p), gvec(:, p))
      xp = x_shape_points(:, p)
      do k = indptr(p) + 1, indptr(p + 1)
        if (values(k) == 0d0) cycle  ! a Verlet candidate outside the support (grad N = 0 too)
        a = indices(k) + 1
        d = xp - x_shape_nodes(:, a)
        work(1, a, c) = work(1, a, c) + mp * values(k)
        work(2:4, a, c) = work(2:4, a, c) - values(k) * (matmul(sg, d) + sv)
        work(5, a, c) = work(5, a, c) + one
      end do
    end do
  end do
  !$omp end parallel do
  !$omp parallel do private(a, c) schedule(static)
  do a = 1, n
    nodal_mass(a) = work(1, a, 1)
    force(:, a) = work(2:4, a, 1)
    intact(a) = work(5, a, 1)
    do c = 2, nchunk
      nodal_mass(a) = nodal_mass(a) + work(1, a, c)
      force(:, a) = force(:, a) + work(2:4, a, c)
      intact(a) = intact(a) + work(5, a, c)
    end do
  end do
  !$omp end parallel do
end subroutine nodal_mass_and_force

! Material-point update (Algorithm 1, lines 4-5): x_p <- sum_a N_a(x_p) x_a,k+1,
! dF = sum_a x_a,k+1 (x) grad N_a(x_p), F_new = dF F_old, V <- det(dF) V; jac = det(dF). Both
! are summed relative to the point, u_a = x_a,k+1 - xs_p (sum_a N_a = 1, sum_a grad N_a = 0), so
! that no term is larger than the result: x_p <- xs_p + sum_a N_a u_a and, with the gradients'
! coefficients, dF = (sum_a N_a u_a (x) (xs_p - xs_a)) gmat_p + (sum_a N_a u_a) (x) gvec_p
! (gmat_p is symmetric), one 3 x 3 sum a point;
! and the smallest and largest principal stretches of F_new (square roots of the eigenvalues
! of F F^T), which scale the CFL length and the max-ent spacing of the point.
! A frozen point (frozen(p) /= 0: a discarded one, whose row is zeros) keeps its state:
! F_new = F_old, jac = 1, and x_points, volume and the stretches are not written.
subroutine material_point_kinematics(n, m, nnz, indptr, indices, values, gmat, gvec, &
                                     x_shape_points, x_shape_nodes, x_nodes, frozen, x_points, &
                                     f_old, f_new, volume, jac, stretch_min, stretch_max)
  implicit none
  integer, intent(in) :: n, m, nnz
  integer, intent(in) :: indptr(m + 1), indices(nnz), frozen(m)
  real(8), intent(in) :: values(nnz), gmat(3, 3, m), gvec(3, m)
  real(8), intent(in) :: x_shape_points(3, m), x_shape_nodes(3, n), x_nodes(3, n), f_old(3, 3, m)
  real(8), intent(inout) :: x_points(3, m), f_new(3, 3, m), volume(m), jac(m)
  real(8), intent(inout) :: stretch_min(m), stretch_max(m)
  integer :: p, k, a, j
  real(8) :: xp(3), xs(3), w(3), d(3), sm(3, 3), df(3, 3), det, ft(3, 3), lam2(3), axes(3, 3)
  !$omp parallel do private(p, k, a, j, xp, xs, w, d, sm, df, det, ft, lam2, axes) schedule(static)
  do p = 1, m
    if (frozen(p) /= 0) then
      f_new(:, :, p) = f_old(:, :, p)
      jac(p) = 1d0
      cycle
    end if
    xp = 0d0
    sm = 0d0
    xs = x_shape_points(:, p)
    do k = indptr(p) + 1, indptr(p + 1)
      if (values(k) == 0d0) cycle  ! a Verlet candidate outside the support (grad N = 0 too)
      a = indices(k) + 1
      w = values(k) * (x_nodes(:, a) - xs)
      d = xs - x_shape_nodes(:, a)
      xp = xp + w
      do j = 1, 3
        sm(:, j) = sm(:, j) + w * d(j)
      end do
    end do
    df = matmul(sm, gmat(:, :, p))
    do j = 1, 3
      df(:, j) = df(:, j) + xp * gvec(j, p)
    end do
    call tensor_det3(df, det)
    x_points(:, p) = xs + xp
    ! Stored blocks are transposes (fortran/README.md): (dF F)^T = F^T dF^T.
    ft = matmul(f_old(:, :, p), transpose(df))
    f_new(:, :, p) = ft
    volume(p) = det * volume(p)
    jac(p) = det
    call tensor_sym_eig3(matmul(transpose(ft), ft), lam2, axes)  ! F F^T from the stored F^T
    stretch_min(p) = sqrt(max(minval(lam2), 0d0))
    stretch_max(p) = sqrt(max(maxval(lam2), 0d0))
  end do
  !$omp end parallel do
end subroutine material_point_kinematics

! Interpolation of a nodal vector field to the material points: u_p = sum_a N_a(x_p) u_a.
subroutine interpolate_to_points(n, m, nnz, indptr, indices, values, u_nodes, u_points)
  implicit none
  integer, intent(in) :: n, m, nnz
  integer, intent(in) :: indptr(m + 1), indices(nnz)
  real(8), intent(in) :: values(nnz), u_nodes(3, n)
  real(8), intent(inout) :: u_points(3, m)
  integer :: p, k
  real(8) :: up(3)
  !$omp parallel do private(p, k, up) schedule(static)
  do p = 1, m
    up = 0d0
    do k = indptr(p) + 1, indptr(p + 1)
      up = up + values(k) * u_nodes(:, indices(k) + 1)
    end do
    u_points(:, p) = up
  end do
  !$omp end parallel do
end subroutine interpolate_to_points

! Work done on the material points over a step, per unit reference volume, by the trapezoidal
! rule on the first Piola-Kirchhoff stress P = J sigma F^-T:
!   dw_p = 1/2 (P_old + P_new) : (F_new - F_old).
! Summed with the reference volumes it is the work of the internal forces, whatever the material.
subroutine stress_work_increment(m, f_old, f_new, sigma_old, sigma_new, dw)
  implicit none
  integer, intent(in) :: m
  real(8), intent(in) :: f_old(3, 3, m), f_new(3, 3, m), sigma_old(3, 3, m), sigma_new(3, 3, m)
  real(8), intent(inout) :: dw(m)
  integer :: p
  real(8) :: p_old(3, 3), p_new(3, 3)
  !$omp parallel do private(p, p_old, p_new) schedule(static)
  do p = 1, m
    ! transposed blocks throughout (fortran/README.md): P^T = J F^-1 sigma, and A:B = A^T:B^T
    call first_piola_transposed(f_old(:, :, p), sigma_old(:, :, p), p_old)
    call first_piola_transposed(f_new(:, :, p), sigma_new(:, :, p), p_new)
    dw(p) = 0.5d0 * sum((p_old + p_new) * (f_new(:, :, p) - f_old(:, :, p)))
  end do
  !$omp end parallel do
contains
  ! Given the transposed deformation gradient ft = F^T and sigma (symmetric), P^T = J F^-1 sigma,
  ! with J F^-1 = adj(F) = transpose(adj(F^T)) (finite even where F is singular).
  subroutine first_piola_transposed(ft, sigma, pt)
    real(8), intent(in) :: ft(3, 3), sigma(3, 3)
    real(8), intent(out) :: pt(3, 3)
    real(8) :: adj(3, 3)
    call tensor_adjugate3(ft, adj)
    pt = matmul(transpose(adj), sigma)
  end subroutine first_piola_transposed
end subroutine stress_work_increment
