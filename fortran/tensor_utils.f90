! Small 3x3 tensor helpers shared by the constitutive kernels (plain subroutines, no state).

! Determinant of a 3x3 matrix (cofactor expansion along the first row).
subroutine tensor_det3(a, d)
  implicit none
  real(8), intent(in) :: a(3, 3)
  real(8), intent(out) :: d
  d = a(1, 1) * (a(2, 2) * a(3, 3) - a(2, 3) * a(3, 2)) &
    - a(1, 2) * (a(2, 1) * a(3, 3) - a(2, 3) * a(3, 1)) &
    + a(1, 3) * (a(2, 1) * a(3, 2) - a(2, 2) * a(3, 1))
end subroutine tensor_det3

! Inverse of a 3x3 matrix by its adjugate; d is the determinant (the caller checks d /= 0).
subroutine tensor_inv3(a, ainv, d)
  implicit none
  real(8), intent(in) :: a(3, 3)
  real(8), intent(out) :: ainv(3, 3), d
  ainv(1, 1) = a(2, 2) * a(3, 3) - a(2, 3) * a(3, 2)
  ainv(1, 2) = a(1, 3) * a(3, 2) - a(1, 2) * a(3, 3)
  ainv(1, 3) = a(1, 2) * a(2, 3) - a(1, 3) * a(2, 2)
  ainv(2, 1) = a(2, 3) * a(3, 1) - a(2, 1) * a(3, 3)
  ainv(2, 2) = a(1, 1) * a(3, 3) - a(1, 3) * a(3, 1)
  ainv(2, 3) = a(1, 3) * a(2, 1) - a(1, 1) * a(2, 3)
  ainv(3, 1) = a(2, 1) * a(3, 2) - a(2, 2) * a(3, 1)
  ainv(3, 2) = a(1, 2) * a(3, 1) - a(1, 1) * a(3, 2)
  ainv(3, 3) = a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)
  d = a(1, 1) * ainv(1, 1) + a(1, 2) * ainv(2, 1) + a(1, 3) * ainv(3, 1)
  ainv = ainv / d
end subroutine tensor_inv3

! Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations:
! a = v diag(w) v^T, the columns of v orthonormal eigenvectors. Converges to round-off in a few
! sweeps whatever the eigenvalue multiplicity (no closed-form cancellation).
subroutine tensor_sym_eig3(a, w, v)
  implicit none
  real(8), intent(in) :: a(3, 3)
  real(8), intent(out) :: w(3), v(3, 3)
  real(8) :: b(3, 3), off, scale, theta, t, c, s, tau, bpq, g, h
  integer :: sweep, p, q, r, k
  integer, parameter :: pairs(2, 3) = reshape([1, 2, 1, 3, 2, 3], [2, 3])
  b = 0.5d0 * (a + transpose(a))
  v = 0d0
  v(1, 1) = 1d0
  v(2, 2) = 1d0
  v(3, 3) = 1d0
  do sweep = 1, 50
    off = b(1, 2)**2 + b(1, 3)**2 + b(2, 3)**2
    scale = b(1, 1)**2 + b(2, 2)**2 + b(3, 3)**2
    if (off <= 1d-34 * scale .or. off == 0d0) exit
    do k = 1, 3
      p = pairs(1, k)
      q = pairs(2, k)
      bpq = b(p, q)
      if (bpq == 0d0) cycle
      ! rotation angle that annihilates b(p, q) (smaller root, numerically stable)
      theta = (b(q, q) - b(p, p)) / (2d0 * bpq)
      t = sign(1d0, theta) / (abs(theta) + sqrt(theta**2 + 1d0))
      c = 1d0 / sqrt(t**2 + 1d0)
      s = t * c
      tau = s / (1d0 + c)
      b(p, p) = b(p, p) - t * bpq
      b(q, q) = b(q, q) + t * bpq
      b(p, q) = 0d0
      b(q, p) = 0d0
      r = 6 - p - q
      g = b(r, p)
      h = b(r, q)
      b(r, p) = g - s * (h + g * tau)
      b(r, q) = h + s * (g - h * tau)
      b(p, r) = b(r, p)
      b(q, r) = b(r, q)
      do r = 1, 3
        g = v(r, p)
        h = v(r, q)
        v(r, p) = g - s * (h + g * tau)
        v(r, q) = h + s * (g - h * tau)
      end do
    end do
  end do
  w = [b(1, 1), b(2, 2), b(3, 3)]
end subroutine tensor_sym_eig3
