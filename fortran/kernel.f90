!> The SPH kernel: the Gaussian of Sugiura, Kobayashi & Inutsuka 2018, Eq. (5),
!>     W(r, h) = (1 / (h sqrt(pi)))^3 exp(-q^2),   q = r / h,
!> truncated at q = Q (runtime parameter q_max, default 3, DESIGN.md) so that neighbour sums are
!> finite. A hard cut would leave W and dW/dr discontinuous at Q h, and the jump acts like a
!> missing delta function in the gradient: the moment sum_j V_j (x_j - x_i) (x) grad W would be
!> 0.9975 I instead of I, and on a lattice the pairs at exactly r = Q h would count or not by
!> round-off. So the Gaussian is tapered so that both its value and slope vanish at Q:
!>     W(q) = C / h^3 [exp(-q^2) - E (1 + Q^2 - q^2)]   for q < Q, 0 beyond,   E = exp(-Q^2),
!>     (1/r) dW/dr = -(2 / h^2) C / h^3 [exp(-q^2) - E],
!> with C fixed by the normalisation 4 pi int_0^Q q^2 W dq h^3 = 1:
!>     1 / C = 4 pi [(sqrt(pi)/4) erf(Q) - (Q/2) E - E ((1 + Q^2) Q^3 / 3 - Q^5 / 5)].
!> At Q = 3 the taper changes W by at most 1.2e-3 of W(0). The kernel-enclosed mass fraction used
!> to soften gravity (Eq. 7) is the integral of the same function,
!>     F(q) = 4 pi C [(sqrt(pi)/4) erf(q) - (q/2) exp(-q^2) - E ((1 + Q^2) q^3 / 3 - q^5 / 5)],
!> F = 1 for q >= Q, so density, forces and gravity softening use one kernel.
module kernel
  use kinds, only: dp
  use constants, only: pi, sqrt_pi
  implicit none
  private
  public :: kernel_set_support, kernel_support, kernel_w, kernel_grad_factor, &
            kernel_enclosed_fraction, kernel_constants

  real(dp), save :: q_max = 3.0_dp
  real(dp), save :: taper = 1.2340980408667956e-4_dp   ! E = exp(-Q^2)
  real(dp), save :: norm_c = 0.1817628235509465_dp      ! C at Q = 3

contains

  !> Sets the truncation radius Q in units of h.
  subroutine kernel_set_support(q)
    real(dp), intent(in) :: q
    q_max = q
    taper = exp(-q * q)
    norm_c = 1.0_dp / (4.0_dp * pi * (0.25_dp * sqrt_pi * erf(q) - 0.5_dp * q * taper &
                                      - taper * ((1.0_dp + q * q) * q**3 / 3.0_dp - q**5 / 5.0_dp)))
  end subroutine kernel_set_support

  pure real(dp) function kernel_support()
    kernel_support = q_max
  end function kernel_support

  !> The constants of the current kernel: Q, E = exp(-Q^2) and C (see the header).
  pure subroutine kernel_constants(q, e, c)
    real(dp), intent(out) :: q, e, c
    q = q_max
    e = taper
    c = norm_c
  end subroutine kernel_constants

  !> W(r, h) from the squared distance r2 (m^2); units m^-3.
  pure elemental real(dp) function kernel_w(r2, h) result(w)
    real(dp), intent(in) :: r2, h
    real(dp) :: s
    s = r2 / (h * h)
    if (s >= q_max * q_max) then
      w = 0.0_dp
    else
      w = norm_c / h**3 * (exp(-s) - taper * (1.0_dp + q_max * q_max - s))   ! Eq. (5), tapered
    end if
  end function kernel_w

  !> The factor g with grad_i W(x_i - x_j) = g (x_i - x_j): g = (1/r) dW/dr (m^-5).
  pure elemental real(dp) function kernel_grad_factor(r2, h) result(g)
    real(dp), intent(in) :: r2, h
    real(dp) :: s
    s = r2 / (h * h)
    if (s >= q_max * q_max) then
      g = 0.0_dp
    else
      g = -2.0_dp * norm_c / h**5 * (exp(-s) - taper)                         ! Eq. (5), d/dr
    end if
  end function kernel_grad_factor

  !> Fraction of a particle's mass inside radius r (m) of the kernel (Eq. 7).
  pure elemental real(dp) function kernel_enclosed_fraction(r, h) result(f)
    real(dp), intent(in) :: r, h
    real(dp) :: q
    q = r / h
    if (q >= q_max) then
      f = 1.0_dp
    else
      ! Eq. (7): m_hat_j / m_j, the kernel's mass inside r
      f = 4.0_dp * pi * norm_c * (0.25_dp * sqrt_pi * erf(q) - 0.5_dp * q * exp(-q * q) &
                                  - taper * ((1.0_dp + q_max * q_max) * q**3 / 3.0_dp - q**5 / 5.0_dp))
    end if
  end function kernel_enclosed_fraction

end module kernel
