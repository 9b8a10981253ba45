! Compressible Neo-Hookean hyperelasticity, the elastic reference material of the solver tests:
!   W = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2          (per unit reference volume)
!   sigma = (mu (B - I) + lambda ln J I) / J                    (Cauchy)
! Points with skip(p) /= 0 (failed points) are left untouched.
subroutine neo_hookean(m, mu, lambda, f, skip, stress, energy_density)
  implicit none
  integer, intent(in) :: m
  integer, intent(in) :: skip(m)
  real(8), intent(in) :: mu, lambda, f(3, 3, m)
  real(8), intent(inout) :: stress(3, 3, m), energy_density(m)
  integer :: p, i
  real(8) :: fp(3, 3), b(3, 3), det, logj
  !$omp parallel do private(p, i, fp, b, det, logj) schedule(static)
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
    energy_density(p) = 0.5d0 * mu * (b(1, 1) + b(2, 2) + b(3, 3) - 3d0) - mu * logj &
                        + 0.5d0 * lambda * logj**2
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
end subroutine neo_hookean
