!> Tillotson equation of state (Tillotson 1962; formulation of Melosh 1989, Benz & Asphaug 1999),
!> pressure p(rho, u) and bulk sound speed c_s, used by Sugiura et al. 2018 (Sect. 2.1) for basalt.
!>
!> With eta = rho / rho0, mu = eta - 1, omega = u / (E0 eta^2) + 1, z = rho0 / rho - 1:
!>   compressed (rho >= rho0) and cold expanded (rho < rho0, u <= E_iv):
!>       p_c = (a + b / omega) rho u + A mu + B mu^2
!>   hot expanded (rho < rho0, u >= E_cv):
!>       p_e = a rho u + (b rho u / omega + A mu exp(-beta z)) exp(-alpha z^2)
!>   hybrid (rho < rho0, E_iv < u < E_cv):
!>       p = ((u - E_iv) p_e + (E_cv - u) p_c) / (E_cv - E_iv)
!> p is continuous across every regime boundary (p_c = p_e at rho = rho0; the hybrid blend equals
!> p_c at E_iv and p_e at E_cv).
!>
!> Cold expanded state (the choice the paper leaves open, DESIGN.md): the elastic part
!> A mu + B mu^2 of p_c has its minimum -A^2 / (4 B) at mu = -A / (2 B) (rho = 0.5 rho0 for basalt)
!> and rises again for lower densities, which would give dp/drho < 0 (an imaginary sound speed and
!> a numerical instability). Below the density rho_min_cold (default rho0 (1 - A / (2 B)), the
!> minimum) the elastic part is held at its value at rho_min_cold: a cut-off that keeps p continuous
!> and non-decreasing in rho. Tension beyond what the rock can bear is removed by the damage model.
!>
!> Bulk sound speed: c_s^2 = (dp/drho)_u + p / rho^2 (dp/du)_rho, from analytic derivatives in each
!> regime (the hybrid includes the derivative of its weights), floored at
!> cs_min_fraction * sqrt(A / rho0) where the cold-expanded curve is flat or p < 0 makes c_s^2 <= 0.
!> u is floored at 0 inside the EoS so that omega >= 1.
!>
!> Two ways in: eos_evaluate(imat, ...) with the material table that a run loads (slots
!> 1 .. max_materials), and tillotson_evaluate(mat, ...) with a record passed as an argument
!> (tillotson_parameters), which touches no module state: stand-alone evaluations
!> (pyexp.eos.tillotson) cannot change the table of a run between or during its calls.
module eos_tillotson
  use kinds, only: dp, i4
  implicit none
  private
  public :: max_materials, n_material_values, tillotson_material, tillotson_parameters, &
            tillotson_evaluate, eos_set_material, eos_evaluate, eos_material_values, &
            eos_shear_modulus, eos_rho0, eos_bulk_modulus

  integer(i4), parameter :: max_materials = 8
  !> the number of reals in a material record (eos_material_values)
  integer(i4), parameter :: n_material_values = 13

  type :: tillotson_material
    real(dp) :: rho0 = 2700.0_dp      ! kg m^-3
    real(dp) :: a = 0.5_dp            ! dimensionless
    real(dp) :: b = 1.5_dp
    real(dp) :: bulk_a = 2.67e10_dp   ! A, Pa
    real(dp) :: bulk_b = 2.67e10_dp   ! B, Pa
    real(dp) :: e0 = 4.87e8_dp        ! J kg^-1
    real(dp) :: e_iv = 4.72e6_dp
    real(dp) :: e_cv = 1.82e7_dp
    real(dp) :: alpha = 5.0_dp
    real(dp) :: beta = 5.0_dp
    real(dp) :: shear_modulus = 2.27e10_dp  ! Pa
    real(dp) :: rho_min_cold = 1350.0_dp    ! kg m^-3
    real(dp) :: cs_min = 31.4_dp            ! m s^-1
  end type tillotson_material

  type(tillotson_material), save :: materials(max_materials)

contains

  !> The material record of the given parameters (SI; cs_min_fraction in units of sqrt(A / rho0)).
  pure function tillotson_parameters(rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                                     shear_modulus, rho_min_cold, cs_min_fraction) result(mat)
    real(dp), intent(in) :: rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta
    real(dp), intent(in) :: shear_modulus, rho_min_cold, cs_min_fraction
    type(tillotson_material) :: mat
    mat = tillotson_material(rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                             shear_modulus, rho_min_cold, cs_min_fraction * sqrt(bulk_a / rho0))
  end function tillotson_parameters

  subroutine eos_set_material(imat, rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                              shear_modulus, rho_min_cold, cs_min_fraction)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta
    real(dp), intent(in) :: shear_modulus, rho_min_cold, cs_min_fraction
    materials(imat) = tillotson_parameters(rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                                           shear_modulus, rho_min_cold, cs_min_fraction)
  end subroutine eos_set_material

  !> The record of slot imat as reals, in the order of tillotson_material (cs_min in m/s).
  pure function eos_material_values(imat) result(values)
    integer(i4), intent(in) :: imat
    real(dp) :: values(n_material_values)
    associate (mat => materials(imat))
      values = [mat%rho0, mat%a, mat%b, mat%bulk_a, mat%bulk_b, mat%e0, mat%e_iv, mat%e_cv, &
                mat%alpha, mat%beta, mat%shear_modulus, mat%rho_min_cold, mat%cs_min]
    end associate
  end function eos_material_values

  pure real(dp) function eos_shear_modulus(imat)
    integer(i4), intent(in) :: imat
    eos_shear_modulus = materials(imat)%shear_modulus
  end function eos_shear_modulus

  pure real(dp) function eos_rho0(imat)
    integer(i4), intent(in) :: imat
    eos_rho0 = materials(imat)%rho0
  end function eos_rho0

  pure real(dp) function eos_bulk_modulus(imat)
    integer(i4), intent(in) :: imat
    eos_bulk_modulus = materials(imat)%bulk_a
  end function eos_bulk_modulus

  !> p_c and its partial derivatives (dp/drho at constant u, dp/du at constant rho).
  pure subroutine compressed_branch(mat, rho, u, p, p_rho, p_u)
    type(tillotson_material), intent(in) :: mat
    real(dp), intent(in) :: rho, u
    real(dp), intent(out) :: p, p_rho, p_u
    real(dp) :: eta, mu, omega, domega_drho, domega_du, thermal

    eta = rho / mat%rho0
    omega = u / (mat%e0 * eta * eta) + 1.0_dp
    domega_drho = -2.0_dp * (omega - 1.0_dp) / rho
    domega_du = 1.0_dp / (mat%e0 * eta * eta)
    thermal = mat%a + mat%b / omega
    if (rho < mat%rho_min_cold) then
      mu = mat%rho_min_cold / mat%rho0 - 1.0_dp
      p_rho = 0.0_dp
    else
      mu = eta - 1.0_dp
      p_rho = (mat%bulk_a + 2.0_dp * mat%bulk_b * mu) / mat%rho0
    end if
    p = thermal * rho * u + mat%bulk_a * mu + mat%bulk_b * mu * mu
    p_rho = p_rho + thermal * u - mat%b / (omega * omega) * rho * u * domega_drho
    p_u = thermal * rho - mat%b / (omega * omega) * rho * u * domega_du
  end subroutine compressed_branch

  pure subroutine expanded_branch(mat, rho, u, p, p_rho, p_u)
    type(tillotson_material), intent(in) :: mat
    real(dp), intent(in) :: rho, u
    real(dp), intent(out) :: p, p_rho, p_u
    real(dp) :: eta, mu, omega, domega_drho, domega_du, z, dz_drho, e_beta, f_alpha, t, dt_drho

    eta = rho / mat%rho0
    mu = eta - 1.0_dp
    omega = u / (mat%e0 * eta * eta) + 1.0_dp
    domega_drho = -2.0_dp * (omega - 1.0_dp) / rho
    domega_du = 1.0_dp / (mat%e0 * eta * eta)
    z = mat%rho0 / rho - 1.0_dp
    dz_drho = -mat%rho0 / (rho * rho)
    e_beta = exp(-mat%beta * z)
    f_alpha = exp(-mat%alpha * z * z)
    t = mat%b * rho * u / omega + mat%bulk_a * mu * e_beta
    dt_drho = mat%b * u / omega - mat%b * rho * u / (omega * omega) * domega_drho &
              + mat%bulk_a / mat%rho0 * e_beta - mat%beta * mat%bulk_a * mu * e_beta * dz_drho
    p = mat%a * rho * u + t * f_alpha
    p_rho = mat%a * u + dt_drho * f_alpha - 2.0_dp * mat%alpha * z * dz_drho * t * f_alpha
    p_u = mat%a * rho + f_alpha * (mat%b * rho / omega &
                                   - mat%b * rho * u / (omega * omega) * domega_du)
  end subroutine expanded_branch

  !> Pressure p (Pa) and bulk sound speed cs (m/s) of material imat of the table at density rho
  !> (kg m^-3) and specific internal energy u (J/kg).
  pure elemental subroutine eos_evaluate(imat, rho, u, p, cs)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: rho, u
    real(dp), intent(out) :: p, cs
    call tillotson_evaluate(materials(imat), rho, u, p, cs)
  end subroutine eos_evaluate

  !> Pressure p (Pa) and bulk sound speed cs (m/s) of the material record mat at density rho
  !> (kg m^-3) and specific internal energy u (J/kg).
  pure elemental subroutine tillotson_evaluate(mat, rho, u, p, cs)
    type(tillotson_material), intent(in) :: mat
    real(dp), intent(in) :: rho, u
    real(dp), intent(out) :: p, cs
    real(dp) :: uu, p_rho, p_u, pc, pc_rho, pc_u, pe, pe_rho, pe_u, w, c2

    uu = max(u, 0.0_dp)
    if (rho >= mat%rho0 .or. uu <= mat%e_iv) then
      call compressed_branch(mat, rho, uu, p, p_rho, p_u)
    else if (uu >= mat%e_cv) then
      call expanded_branch(mat, rho, uu, p, p_rho, p_u)
    else
      call compressed_branch(mat, rho, uu, pc, pc_rho, pc_u)
      call expanded_branch(mat, rho, uu, pe, pe_rho, pe_u)
      w = (uu - mat%e_iv) / (mat%e_cv - mat%e_iv)
      p = w * pe + (1.0_dp - w) * pc
      p_rho = w * pe_rho + (1.0_dp - w) * pc_rho
      p_u = w * pe_u + (1.0_dp - w) * pc_u + (pe - pc) / (mat%e_cv - mat%e_iv)
    end if
    c2 = p_rho + p / (rho * rho) * p_u
    cs = sqrt(max(c2, mat%cs_min * mat%cs_min))
  end subroutine tillotson_evaluate

end module eos_tillotson
