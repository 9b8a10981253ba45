! Compressible Neo-Hookean hyperelasticity, the elastic reference material of the solver tests:
!   W = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2          (per unit reference volume)
!   sigma = (mu (B - I) + lambda ln J I) / J                    (Cauchy)
! energy_density is W (tensile = 0) or its tensile part W+ (tensile = 1), the energy handed to
! eigenerosion (docs/eigenerosion.md "Tension-only energy"). W splits exactly over the principal
! stretches lambda_i (c_i = lambda_i^2 the eigenvalues of B = F F^T):
!   W = sum_i mu/2 (c_i - 1 - ln c_i) + lambda/2 (ln J)^2 ,
! each term >= 0 and zero at c_i = 1, ln J = 0. The spectral split (Miehe, Welschinger &
! Hofacker 2010) keeps the stretched directions and the volume increase:
!   W+ = sum_{c_i > 1} mu/2 (c_i - 1 - ln c_i) + lambda/2 <ln J>+^2 .
! With d_i the eigenvalues of B - I (formed as such, no cancellation), c_i - 1 - ln c_i is
! d_i - log1p(d_i). The stress is the same for both. Points with skip(p) /= 0 (failed points)
! are left untouched.
subroutine neo_hookean(m, mu, lambda, tensile, f, skip, stress, energy_density)
  implicit none
  integer, intent(in) :: m, tensile
  integer, intent(in) :: skip(m)
  real(8), intent(in) :: mu, lambda, f(3, 3, m)
  real(8), intent(inout) :: stress(3, 3, m), energy_density(m)
  integer :: p, i
  real(8) :: fp(3, 3), b(3, 3), bm(3, 3), d(3), v(3, 3), det, logj, w
  !$omp parallel do private(p, i, fp, b, bm, d, v, det, logj, w) schedule(static)
  do p = 1, m
    if (skip(p) /= 0) cycle
    fp = transpose(f(:, :, p))
    call tensor_det3(fp, det)
    if (det <= 0d0) then
      stress(:, :, p) = ieee_nan()
      energy_density(p) = ieee_nan()
      cycle
    end if
    logj = log(det)
    b = matmul(fp, transpose(fp))
    if (tensile == 0) then
      energy_density(p) = 0.5d0 * mu * (b(1, 1) + b(2, 2) + b(3, 3) - 3d0) - mu * logj &
                          + 0.5d0 * lambda * logj**2
    else
      bm = b
      do i = 1, 3
        bm(i, i) = bm(i, i) - 1d0
      end do
      call tensor_sym_eig3(bm, d, v)
      w = 0d0
      do i = 1, 3
        if (d(i) > 0d0) w = w + 0.5d0 * mu * (d(i) - log1p(d(i)))
      end do
      if (logj > 0d0) w = w + 0.5d0 * lambda * logj**2
      energy_density(p) = w
    end if
    do i = 1, 3
      b(i, i) = b(i, i) - 1d0 + lambda / mu * logj
    end do
    stress(:, :, p) = mu / det * b
  end do
  !$omp end parallel do
contains
  pure real(8) function ieee_nan()
    use, intrinsic :: ieee_arithmetic, only: ieee_value, ieee_quiet_nan
    ieee_nan = ieee_value(1d0, ieee_quiet_nan)
  end function ieee_nan
  ! ln(1 + x) accurate for small x (Goldberg 1991, Theorem 4): the rounding of 1 + x cancels
  pure real(8) function log1p(x)
    real(8), intent(in) :: x
    real(8) :: u
    u = 1d0 + x
    if (u == 1d0) then
      log1p = x
    else
      log1p = log(u) * x / (u - 1d0)
    end if
  end function log1p
end subroutine neo_hookean
