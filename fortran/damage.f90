!> Fracture: the Grady & Kipp (1980) model as implemented in SPH by Benz & Asphaug (1995),
!> used by Sugiura et al. 2018 (Sect. 2.2) with the basalt flaw parameters of Benz & Asphaug 1999.
!>
!> Each particle holds activation strains eps_j (ascending; seeded per body in pyexp.flaws).
!> Local tensile strain: eps = sigma_1 / E, with sigma_1 the largest principal value of the
!>     undamaged stress sigma = -p I + S (p from the EoS before the relief of Eq. 12) and
!>     E = 9 K mu / (3 K + mu) Young's modulus (K = A of Tillotson); compressive states
!>     (sigma_1 <= 0) activate nothing.
!> n_act = number of the particle's flaws with eps_j < eps; while n_act >= 1 and
!>     D < n_act / n_tot (the active flaws bound the damage), each active flaw grows a crack of
!>     volume fraction (c_g t / R_s)^3, so that D = n_act (c_g t / R_s)^3 and
!>         d(D^(1/3))/dt = n_act^(1/3) c_g / R_s,   c_g = crack_speed_fraction (0.4) * c_L,
!>     c_L = sqrt((K + 4/3 mu) / rho0) and R_s = crack_size_factor * h (the particle's size;
!>     default 1 h); otherwise 0. D^(1/3) is the integrated quantity, so D grows as t^3.
!>     The exponent 1/3 of n_act is a config value (Numerics.damage_flaw_exponent): with 1/3 a
!>     particle's damage under a steadily rising strain grows as D ~ eps^m t^3, which gives the
!>     Grady & Kipp (1980) strength sigma_f ~ (strain rate)^(3/(m+3)); with 1 (each active flaw
!>     adds c_g / R_s to the rate of D^(1/3), as miluphcuda does) the same argument gives
!>     (strain rate)^(1/(m+1)). pyexp.verification.strain_rate_dependence measures both.
!> D never decreases and never exceeds 1 (enforced after each update), and never exceeds the
!>     bound n_act / n_tot of the evaluation before the step by more than one step's growth.
!> Damage relieves tension, Eq. (12): p_d = (1 - D) p for p < 0. Its effect on the deviatoric
!> stress is through the yield strength, which blends from intact rock (D = 0) to the friction of
!> damaged rock (D = 1), module plasticity (Jutzi 2015); a fully damaged particle at p_d <= 0 has
!> no shear strength, so fully damaged material carries no tension at all.
module damage
  use kinds, only: dp, i4
  use constants, only: pi
  use eos_tillotson, only: eos_shear_modulus, eos_bulk_modulus, eos_rho0, max_materials
  implicit none
  private
  public :: damage_set_material, damage_set_parameters, damage_rates, damage_limit, &
            principal_max, youngs_modulus, damage_relieved_pressure

  real(dp), save :: crack_speed_fraction(max_materials) = 0.4_dp
  real(dp), save :: crack_size_factor = 1.0_dp
  ! exponent a of d(D^(1/3))/dt = n_act^a c_g / R_s: 1/3 = the crack volumes of the active flaws
  ! add (Grady & Kipp 1980 scaling); 1 = their rates add (the reading of miluphcuda)
  real(dp), save :: flaw_count_exponent = 1.0_dp / 3.0_dp

contains

  subroutine damage_set_material(imat, speed_fraction)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: speed_fraction
    crack_speed_fraction(imat) = speed_fraction
  end subroutine damage_set_material

  subroutine damage_set_parameters(size_factor, count_exponent)
    real(dp), intent(in) :: size_factor, count_exponent
    crack_size_factor = size_factor
    flaw_count_exponent = count_exponent
  end subroutine damage_set_parameters

  !> Eq. (12): the damage-relieved pressure p_d = (1 - D) p for p < 0, p for p >= 0, from the
  !> integrated D^(1/3) (dmg3). The one place the relief is written: the SPH pressures of module
  !> sph_solid and api's relieved_pressure call it. D is formed here, inside the expression
  !> (1 - dmg3^3) p, so that the compiler contracts it exactly as it did where the relief was
  !> written out at each use (a D computed by the caller and passed in rounds differently
  !> where fused multiply-adds are formed).
  pure elemental real(dp) function damage_relieved_pressure(p, dmg3) result(p_d)
    real(dp), intent(in) :: p, dmg3
    if (p < 0.0_dp) then
      p_d = (1.0_dp - dmg3**3) * p                  ! Eq. (12)
    else
      p_d = p
    end if
  end function damage_relieved_pressure

  pure real(dp) function youngs_modulus(imat)
    integer(i4), intent(in) :: imat
    real(dp) :: k, mu
    k = eos_bulk_modulus(imat)
    mu = eos_shear_modulus(imat)
    youngs_modulus = 9.0_dp * k * mu / (3.0_dp * k + mu)
  end function youngs_modulus

  !> Largest eigenvalue of the symmetric tensor (xx, yy, zz, xy, xz, yz) (trigonometric method).
  pure real(dp) function principal_max(t) result(lmax)
    real(dp), intent(in) :: t(6)
    real(dp) :: q, p1, p2, p, r, phi, b(6)
    p1 = t(4)**2 + t(5)**2 + t(6)**2
    q = (t(1) + t(2) + t(3)) / 3.0_dp
    if (p1 <= 1.0e-30_dp * (t(1)**2 + t(2)**2 + t(3)**2) .or. p1 == 0.0_dp) then
      lmax = max(t(1), t(2), t(3))
      return
    end if
    p2 = (t(1) - q)**2 + (t(2) - q)**2 + (t(3) - q)**2 + 2.0_dp * p1
    p = sqrt(p2 / 6.0_dp)
    b = t / p
    b(1:3) = (t(1:3) - q) / p
    r = 0.5_dp * (b(1) * (b(2) * b(3) - b(6)**2) - b(4) * (b(4) * b(3) - b(6) * b(5)) &
                  + b(5) * (b(4) * b(6) - b(2) * b(5)))
    r = max(-1.0_dp, min(1.0_dp, r))
    phi = acos(r) / 3.0_dp
    lmax = q + 2.0_dp * p * cos(phi)
  end function principal_max

  !> d(D^(1/3))/dt (s^-1) and the damage bound n_act / n_tot of every particle.
  subroutine damage_rates(n, s, p_intact, mat, h, dmg3, flaw_start, nflaw, flaw_eps, rate, bound)
    integer(i4), intent(in) :: n, nflaw
    real(dp), intent(in) :: s(6, n), p_intact(n), h, dmg3(n)
    integer(i4), intent(in) :: mat(n), flaw_start(n + 1)
    real(dp), intent(in) :: flaw_eps(nflaw)
    real(dp), intent(out) :: rate(n), bound(n)
    real(dp) :: sigma(6), eps, growth
    integer(i4) :: i, j, n_tot, n_act, imat

    !$omp parallel do default(none) schedule(static) private(sigma, eps, growth, j, n_tot, n_act, imat) &
    !$omp   shared(n, rate, flaw_start, bound, dmg3, mat, s, p_intact, flaw_eps, h, &
    !$omp          crack_speed_fraction, crack_size_factor, flaw_count_exponent)
    do i = 1, n
      rate(i) = 0.0_dp
      n_tot = flaw_start(i + 1) - flaw_start(i)
      bound(i) = dmg3(i)**3
      if (n_tot == 0) cycle
      imat = mat(i)
      sigma = s(:, i)
      sigma(1:3) = sigma(1:3) - p_intact(i)
      eps = principal_max(sigma) / youngs_modulus(imat)
      if (eps <= flaw_eps(flaw_start(i))) cycle
      n_act = 0
      do j = flaw_start(i), flaw_start(i + 1) - 1
        if (flaw_eps(j) >= eps) exit
        n_act = n_act + 1
      end do
      bound(i) = max(bound(i), real(n_act, dp) / n_tot)
      if (dmg3(i)**3 < real(n_act, dp) / n_tot) then
        growth = crack_speed_fraction(imat) * sqrt((eos_bulk_modulus(imat) &
                 + 4.0_dp / 3.0_dp * eos_shear_modulus(imat)) / eos_rho0(imat))
        rate(i) = real(n_act, dp)**flaw_count_exponent * growth / (crack_size_factor * h)
      end if
    end do
    !$omp end parallel do
  end subroutine damage_rates

  !> Keeps D^(1/3) monotone, within [0, 1] and within the bound of the last evaluation.
  subroutine damage_limit(n, dmg3, dmg3_old, bound)
    integer(i4), intent(in) :: n
    real(dp), intent(inout) :: dmg3(n)
    real(dp), intent(in) :: dmg3_old(n), bound(n)
    integer(i4) :: i
    !$omp parallel do default(none) shared(n, dmg3, dmg3_old, bound) schedule(static)
    do i = 1, n
      dmg3(i) = max(dmg3_old(i), min(dmg3(i), bound(i)**(1.0_dp / 3.0_dp), 1.0_dp))
    end do
    !$omp end parallel do
  end subroutine damage_limit

end module damage
