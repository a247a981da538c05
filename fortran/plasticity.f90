!> Yield of intact and damaged rock (Jutzi 2015, Planet. Space Sci. 107, 3; Collins, Melosh &
!> Ivanov 2004, Meteorit. Planet. Sci. 39, 217), with the friction of damaged rock of
!> Sugiura et al. 2018, Eqs. (13)-(14):
!>   intact:   Y_i = Y_0 + mu_i p / (1 + mu_i p / (Y_M - Y_0))   for p >= 0,
!>             Y_i = Y_0                                          for p < 0: held at the cohesion
!>             in tension (no pressure dependence), so that tensile failure is the fracture
!>             model's (module damage, Eq. 12), not the yield's,
!>   damaged:  Y_d = mu_d max(p_d, 0),  mu_d = tan(friction angle) (0.839 for 40 deg), Y_d <= Y_i,
!>             so fully damaged rock has no cohesion and no shear strength at p_d <= 0;
!>   blend:    Y = (1 - D) Y_i + D Y_d   (Collins et al. 2004, Jutzi 2015);
!>   materials without intact yield (Y_M <= 0, or Numerics.plasticity off) have Y_i = sqrt(J2), so
!>             Y = (1 - D) sqrt(J2) + D Y_d: the deviatoric stress is still reduced by damage
!>             (Benz & Asphaug 1995) and fully damaged rock keeps only its friction;
!>   return:   S -> f S,  f = min(Y / sqrt(J2), 1),  J2 = S:S / 2   (Eq. 14).
!> p is the pressure before the damage relief of Eq. (12), p_d after it.
module plasticity
  use kinds, only: dp, i4
  use eos_tillotson, only: max_materials
  implicit none
  private
  public :: plasticity_set_material, yield_strength, yield_return

  real(dp), save :: cohesion(max_materials) = 0.0_dp        ! Y_0, Pa
  real(dp), save :: intact_friction(max_materials) = 0.0_dp ! mu_i
  real(dp), save :: yield_limit(max_materials) = 0.0_dp     ! Y_M, Pa
  real(dp), save :: damaged_friction(max_materials) = 0.0_dp ! mu_d
  logical, save :: has_yield(max_materials) = .false.

contains

  !> Y_M <= 0 switches yield off for the material (pure elasticity).
  subroutine plasticity_set_material(imat, y0, mu_i, y_m, mu_d)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: y0, mu_i, y_m, mu_d
    cohesion(imat) = y0
    intact_friction(imat) = mu_i
    yield_limit(imat) = y_m
    damaged_friction(imat) = mu_d
    has_yield(imat) = y_m > 0.0_dp
  end subroutine plasticity_set_material

  pure real(dp) function yield_strength(imat, p, p_d, d) result(y)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: p, p_d, d
    real(dp) :: y_i, y_d
    if (p >= 0.0_dp) then
      ! Collins et al. 2004
      y_i = cohesion(imat) + intact_friction(imat) * p &
            / (1.0_dp + intact_friction(imat) * p / (yield_limit(imat) - cohesion(imat)))
    else
      y_i = cohesion(imat)
    end if
    y_d = min(damaged_friction(imat) * max(p_d, 0.0_dp), y_i)      ! Eq. (13)
    y = (1.0_dp - d) * y_i + d * y_d
  end function yield_strength

  !> Scales S back onto the yield surface where sqrt(J2) > Y; returns the number of particles
  !> that yielded.
  subroutine yield_return(n, s, p_intact, p_damaged, dmg3, mat, n_yielded)
    integer(i4), intent(in) :: n
    real(dp), intent(inout) :: s(6, n)
    real(dp), intent(in) :: p_intact(n), p_damaged(n), dmg3(n)
    integer(i4), intent(in) :: mat(n)
    integer(i4), intent(out) :: n_yielded
    real(dp) :: j2, y, d
    integer(i4) :: i
    n_yielded = 0
    !$omp parallel do default(none) schedule(static) private(j2, y, d) reduction(+:n_yielded) &
    !$omp   shared(n, s, mat, has_yield, p_intact, p_damaged, dmg3, damaged_friction)
    do i = 1, n
      ! Eq. (14): J2 = S:S / 2 (the off-diagonal components appear twice in S:S)
      j2 = 0.5_dp * (s(1, i)**2 + s(2, i)**2 + s(3, i)**2) + s(4, i)**2 + s(5, i)**2 + s(6, i)**2
      if (has_yield(mat(i))) then
        y = yield_strength(mat(i), p_intact(i), p_damaged(i), dmg3(i)**3)
      else
        if (dmg3(i) <= 0.0_dp) cycle
        d = dmg3(i)**3
        ! Eq. (13) for the damaged part
        y = (1.0_dp - d) * sqrt(j2) + d * min(damaged_friction(mat(i)) * max(p_damaged(i), 0.0_dp), sqrt(j2))
      end if
      if (j2 > y * y * (1.0_dp + 1.0e-14_dp)) then
        if (j2 > 0.0_dp) then
          s(:, i) = s(:, i) * (y / sqrt(j2))                  ! Eq. (14), f = Y / sqrt(J2)
        end if
        n_yielded = n_yielded + 1
      end if
    end do
    !$omp end parallel do
  end subroutine yield_return

end module plasticity
