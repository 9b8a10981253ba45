! Eigenerosion: energy-release rate of every intact material point over its epsilon-ball,
! eqs. (3)-(4) of Li, Pandolfi & Ortiz (2014).  See docs/eigenerosion.md.
!
!   G_p = (C eps / m_p) sum_{q in B_eps(p), q intact} m_q W_q,   m_p = sum_{q in B_eps(p), q intact} m_q
!
! W is the incremental free-energy density per unit reference volume [J/m^3], so G is in J/m^2.
! The candidate list (indptr, indices) of p excludes p itself (p is always in its own ball) and may
! hold points farther than eps (a Verlet skin): the true distance is tested here.

! Sums of m_q and m_q W_q over the intact candidates q of one point p lying within eps of x_p.
subroutine ball_sums(m, nnz, p, x, mass, energy_density, failed, indptr, indices, eps2, &
                     ball_mass, ball_energy)
  implicit none
  integer, intent(in) :: m, nnz, p
  real(8), intent(in) :: x(3, m), mass(m), energy_density(m)
  integer, intent(in) :: failed(m), indptr(m + 1), indices(nnz)
  real(8), intent(in) :: eps2
  real(8), intent(out) :: ball_mass, ball_energy
  integer :: k, q
  real(8) :: d(3)

  ball_mass = mass(p)
  ball_energy = mass(p) * energy_density(p)
  do k = indptr(p) + 1, indptr(p + 1)
    q = indices(k) + 1
    if (failed(q) /= 0) cycle
    d = x(:, q) - x(:, p)
    if (d(1) * d(1) + d(2) * d(2) + d(3) * d(3) > eps2) cycle
    ball_mass = ball_mass + mass(q)
    ball_energy = ball_energy + mass(q) * energy_density(q)
  end do
end subroutine ball_sums

! Energy-release rate g(p), eq. (3), of the points listed in sel (0-based; every point, or those
! that can reach G_c, pyotm/erosion.py Eigenerosion.update); g = 0 for failed points. The other
! entries of g are not written.
subroutine energy_release_rate(m, nnz, nsel, x, mass, energy_density, failed, indptr, indices, &
                               sel, c_eps, eps, g)
  implicit none
  integer, intent(in) :: m, nnz, nsel
  real(8), intent(in) :: x(3, m), mass(m), energy_density(m)
  integer, intent(in) :: failed(m), indptr(m + 1), indices(nnz), sel(nsel)
  real(8), intent(in) :: c_eps, eps
  real(8), intent(inout) :: g(m)
  integer :: i, p
  real(8) :: ball_mass, ball_energy

  !$omp parallel do schedule(static) private(p, ball_mass, ball_energy)
  do i = 1, nsel
    p = sel(i) + 1
    if (failed(p) /= 0) then
      g(p) = 0.0d0
      cycle
    end if
    call ball_sums(m, nnz, p, x, mass, energy_density, failed, indptr, indices, eps * eps, &
                   ball_mass, ball_energy)
    g(p) = c_eps * ball_energy / ball_mass
  end do
  !$omp end parallel do
end subroutine energy_release_rate

! counts(p) = number of listed candidates q of an intact point p that are intact and lie within
! `radius` of it (0 for failed p): the listed side of the completeness check of the
! epsilon-lists (pyotm/erosion.py, EpsilonNeighbours).
subroutine count_listed_pairs_within(m, nnz, x, failed, indptr, indices, radius, counts)
  implicit none
  integer, intent(in) :: m, nnz
  real(8), intent(in) :: x(3, m), radius
  integer, intent(in) :: failed(m), indptr(m + 1), indices(nnz)
  integer, intent(inout) :: counts(m)
  integer :: p, k, q
  real(8) :: d(3)

  !$omp parallel do schedule(static) private(k, q, d)
  do p = 1, m
    counts(p) = 0
    if (failed(p) /= 0) cycle
    do k = indptr(p) + 1, indptr(p + 1)
      q = indices(k) + 1
      if (failed(q) /= 0) cycle
      d = x(:, q) - x(:, p)
      if (d(1) * d(1) + d(2) * d(2) + d(3) * d(3) <= radius * radius) counts(p) = counts(p) + 1
    end do
  end do
  !$omp end parallel do
end subroutine count_listed_pairs_within

! holding(p) = 1 where row p of the epsilon-list is one of `rows` (rows(p) /= 0) and lists a
! point q with flagged(q) /= 0, else 0: the points of a rank whose ball may hold a hot point
! (within_reach in pyotm/erosion.py, where the list holds the rows of the rank's points only).
subroutine rows_listing_flagged(m, nnz, indptr, indices, flagged, rows, holding)
  implicit none
  integer, intent(in) :: m, nnz
  integer, intent(in) :: indptr(m + 1), indices(nnz), flagged(m), rows(m)
  integer, intent(inout) :: holding(m)
  integer :: p, k

  !$omp parallel do schedule(static) private(k)
  do p = 1, m
    holding(p) = 0
    if (rows(p) == 0) cycle
    do k = indptr(p) + 1, indptr(p + 1)
      if (flagged(indices(k) + 1) /= 0) then
        holding(p) = 1
        exit
      end if
    end do
  end do
  !$omp end parallel do
end subroutine rows_listing_flagged
