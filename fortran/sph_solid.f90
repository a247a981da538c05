!> SPH for elastic solids (Libersky & Petschek 1991) as written by Sugiura, Kobayashi & Inutsuka
!> 2018, Sect. 2.1, with a constant smoothing length h:
!>   Eq. (1)  continuity        drho_i/dt = -rho_i sum_j (m_j/rho_j) (v_j - v_i) . grad_i W_ij
!>   Eq. (2)  momentum          dv_i/dt   = sum_j m_j (sigma_i/rho_i^2 + sigma_j/rho_j^2 - Pi_ij I) . grad_i W_ij
!>                              (gravity g_ij is added by the gravity module, not here)
!>   Eq. (3)  internal energy   du_i/dt   = -1/2 sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) (v_j - v_i) . grad_i W_ij
!>                                          + (1/rho_i) S_i : sum_j (m_j/rho_j) (v_j - v_i) (x) grad_i W_ij
!>            (the paper's symmetrised deviatoric term with S_i / (rho_i rho_j), rewritten)
!>   Eq. (4)  sigma = -p I + S
!>   Eq. (5)  the Gaussian kernel (module kernel; its gradient is written out in the pair loop)
!>   Eq. (6)  Monaghan artificial viscosity, alpha_vis = 1, beta_vis = 2, eps_vis = 0.01
!>   Eqs. (8)-(10) Hooke's law with the Jaumann rotation terms,
!>            dS/dt = 2 mu_shear (eps - tr(eps)/3 I) + S R^T + R S
!>   Eq. (11) velocity gradient with the Bonet & Lok 1999 correction matrix
!>            L_i = (sum_j (m_j/rho_j) grad_i W_ij (x) (x_j - x_i))^-1   (symmetric for a radial kernel)
!>
!> Bonet-Lok fallback: (bl_max_condition <= 0 switches the correction off: L = I everywhere.)
!> L_i is used only where the matrix being inverted is well conditioned,
!> i.e. its Frobenius condition number ||M|| ||M^-1|| is below bl_max_condition (runtime
!> parameter, default 100; 3 for a particle deep inside a uniform body). Elsewhere (isolated
!> particles, particles with one or two neighbours, thin filaments) L_i = I: the uncorrected SPH
!> gradient, which is bounded. Such particles are counted and reported.
!>
!>   Eq. (12) the pressure of Eqs. (2)-(3) is the damage-relieved p_d (damage_relieved_pressure of
!>            module damage)
!> Stress is stored as six components per particle: xx, yy, zz, xy, xz, yz.
!> Every particle's derivatives are summed over its own (index-sorted) neighbour list, so the
!> result does not depend on the number of threads.
module sph_solid
  use kinds, only: dp, i4, i8
  use errors, only: err_none, err_allocation
  use kernel, only: kernel_support, kernel_constants
  use eos_tillotson, only: eos_evaluate, eos_shear_modulus
  use damage, only: damage_relieved_pressure
  use neighbours, only: nbr_start, nbr_list, nbr_order
  use timers, only: timer_now, timer_add, t_sph_setup, t_sph_pairs
  implicit none
  private
  public :: sph_set_parameters, sph_derivatives, sph_pressures

  real(dp), save :: alpha_vis = 1.0_dp        ! Eq. (6), Sugiura et al. 2018
  real(dp), save :: beta_vis = 2.0_dp         ! Eq. (6)
  real(dp), save :: eps_vis = 0.01_dp         ! the 0.01 h^2 of Eq. (6)
  real(dp), save :: bl_max_condition = 100.0_dp

  ! per-particle quantities computed once per evaluation, not once per pair, and gathered into
  ! the space-filling order of the neighbour lists (index = position, module neighbours)
  ! as one record of 16 reals (128 bytes, two cache lines) per particle: a neighbour's data
  ! arrive in two lines instead of one line from each of eight arrays
  integer(i4), parameter :: r_x = 1, r_v = 4, r_vol = 7, r_rho = 8, r_cs = 9, r_p = 10, r_s = 11
  integer(i4), parameter :: record_size = 16
  !> x (3), v (3), volume m / rho, rho, c_s, p / rho^2, S / rho^2 (6)
  real(dp), allocatable, save :: rec(:, :)
  ! the pair loop's trip count is padded to a multiple of this: 8 doubles fill an AVX-512
  ! vector (and two AVX2 vectors), so the vectorised loop has no scalar remainder
  integer(i4), parameter :: simd_pad = 8

contains

  subroutine sph_set_parameters(alpha, beta, eps, max_condition)
    real(dp), intent(in) :: alpha, beta, eps, max_condition
    alpha_vis = alpha
    beta_vis = beta
    eps_vis = eps
    bl_max_condition = max_condition
  end subroutine sph_set_parameters

  !> Time derivatives of the SPH state at fixed positions; requires current neighbour lists.
  !> Outputs: p, cs (EoS), acc (m s^-2), drho, du, ds (Pa s^-1), and diagnostics: the number of
  !> particles that fell back to L = I, the number of kernel-support pairs, and optionally the
  !> corrected velocity gradient gradv(a, b, i) = d v^a / d x^b.
  !> dmg3: D^(1/3); p returns the damage-relieved pressure p_d of Eq. (12) (used in Eqs. 2 and 3),
  !> p_intact the EoS pressure before the relief. ierr: err_none, or err_allocation (module
  !> errors) when the per-particle records cannot be allocated (nothing is computed then).
  subroutine sph_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, p, p_intact, cs, acc, drho, du, &
                             ds, n_fallback, n_pairs, ierr, gradv)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), v(3, n), m(n), rho(n), u(n), s(6, n), h, dmg3(n)
    integer(i4), intent(in) :: mat(n)
    real(dp), intent(out) :: p(n), p_intact(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n)
    integer(i4), intent(out) :: n_fallback
    integer(i8), intent(out) :: n_pairs
    integer(i4), intent(out) :: ierr
    real(dp), intent(out), optional :: gradv(3, 3, n)

    real(dp) :: rsup2, xi(3), vi(3), r2, g, vol, vg, q_sup, taper, norm_c, inv_h2, grad_norm
    real(dp) :: eps_h2, d1, d2, inv_d12
    real(dp) :: rhoi, pi_r, si(3, 3), pij, muij, vdx, csi, pfac
    real(dp) :: dx1, dx2, dx3, dv1, dv2, dv3, gw1, gw2, gw3, sj1, sj2, sj3, sj4, sj5, sj6
    real(dp) :: m11, m22, m33, m12, m13, m23, a11, a12, a13, a21, a22, a23, a31, a32, a33
    real(dp) :: msum(3, 3), asum(3, 3), lmat(3, 3), grad(3, 3), strain(3, 3), rot(3, 3)
    real(dp) :: dsm(3, 3), ax, ay, az, dui, mj, rhoj, trace, shear
    integer(i4) :: i, ip, j, k, k0, c, a, n_in, n_list, n_padded, max_list
    integer(i4), allocatable :: j_in(:), inside(:)
    real(dp) :: t0
    logical :: ok
    integer :: stat

    t0 = timer_now()
    rsup2 = (kernel_support() * h)**2
    ierr = err_none
    n_fallback = 0
    n_pairs = 0

    if (allocated(rec)) then
      if (size(rec, 2) /= n) deallocate(rec)
    end if
    if (.not. allocated(rec)) then
      allocate(rec(record_size, n), stat=stat)
      if (stat /= 0) then
        ierr = err_allocation
        return
      end if
    end if
    !$omp parallel do default(none) schedule(static) private(i) &
    !$omp   shared(n, nbr_order, mat, rho, u, p_intact, cs, p, dmg3, rec, x, v, m, s)
    do ip = 1, n
      i = nbr_order(ip)
      call eos_evaluate(mat(i), rho(i), u(i), p_intact(i), cs(i))
      p(i) = damage_relieved_pressure(p_intact(i), dmg3(i))        ! Eq. (12)
      rec(r_x:r_x + 2, ip) = x(:, i)
      rec(r_v:r_v + 2, ip) = v(:, i)
      rec(r_vol, ip) = m(i) / rho(i)
      rec(r_rho, ip) = rho(i)
      rec(r_cs, ip) = cs(i)
      rec(r_p, ip) = p(i) / (rho(i) * rho(i))
      rec(r_s:r_s + 5, ip) = s(:, i) / (rho(i) * rho(i))
    end do
    !$omp end parallel do

    call timer_add(t_sph_setup, t0)
    max_list = 0
    !$omp parallel do default(none) shared(n, nbr_start) schedule(static) reduction(max:max_list)
    do ip = 1, n
      max_list = max(max_list, nbr_start(ip + 1) - nbr_start(ip))
    end do
    !$omp end parallel do
    call kernel_constants(q_sup, taper, norm_c)
    inv_h2 = 1.0_dp / (h * h)
    grad_norm = -2.0_dp * norm_c / h**5
    eps_h2 = eps_vis * h * h

    ! default(none): every variable of the pair pass is named here, so a temporary added to the
    ! loop without a clause is a compile error instead of a race
    !$omp parallel default(none) &
    !$omp   shared(n, max_list, nbr_order, nbr_start, nbr_list, rec, rsup2, inv_h2, grad_norm, &
    !$omp          taper, eps_h2, h, alpha_vis, beta_vis, acc, drho, du, ds, gradv, mat, s, &
    !$omp          n_fallback, n_pairs) &
    !$omp   private(j_in, inside, k0, n_list, n_padded, xi, vi, rhoi, csi, pi_r, si, &
    !$omp   m11, m22, m33, m12, m13, m23, a11, a12, a13, a21, a22, a23, a31, a32, a33, &
    !$omp   ax, ay, az, dui, dx1, dx2, dx3, dv1, dv2, dv3, gw1, gw2, gw3, r2, g, vol, mj, rhoj, vg, &
    !$omp   vdx, muij, pij, pfac, d1, d2, inv_d12, sj1, sj2, sj3, sj4, sj5, sj6, n_in, &
    !$omp   msum, asum, lmat, grad, strain, rot, dsm, trace, shear, i, j, k, c, a, ok)
    ! room for the longest list and its padding (the compress stores before it counts)
    allocate(j_in(max_list + simd_pad), inside(max_list))
    !$omp do schedule(dynamic, 128) reduction(+:n_fallback, n_pairs)
    do ip = 1, n
      i = nbr_order(ip)
      xi = rec(r_x:r_x + 2, ip)
      vi = rec(r_v:r_v + 2, ip)
      rhoi = rec(r_rho, ip)
      csi = rec(r_cs, ip)
      pi_r = rec(r_p, ip)
      call unpack_symmetric(rec(r_s:r_s + 5, ip), si)

      ! The list entries inside the kernel support (the list radius includes the skin) are picked
      ! in two passes: a vectorised one that tests each entry's distance, then a branch-free
      ! compress of the indices alone (every index is stored, the count moves only for those
      ! inside). The pair loop below recomputes the separations from the gathered records.
      ! The sums then run over exactly the pairs inside the support in the order of their
      ! indices, so the vectorised reduction splits them into the same SIMD lanes whenever the
      ! list was built: restarts stay bit for bit. (Summing over the whole list with zero
      ! weights beyond the support was not reproducible: the skin entries, which depend on when
      ! the list was built, shift the lanes.)
      k0 = nbr_start(ip)
      n_list = nbr_start(ip + 1) - k0
      !$omp simd private(j, dx1, dx2, dx3)
      do k = 1, n_list
        j = nbr_list(k0 + k - 1)
        dx1 = xi(1) - rec(r_x, j)
        dx2 = xi(2) - rec(r_x + 1, j)
        dx3 = xi(3) - rec(r_x + 2, j)
        inside(k) = merge(1, 0, dx1 * dx1 + dx2 * dx2 + dx3 * dx3 < rsup2)
      end do
      n_in = 0
      do k = 1, n_list
        j_in(n_in + 1) = nbr_list(k0 + k - 1)
        n_in = n_in + inside(k)
      end do
      ! Padded to a whole number of SIMD vectors with the particle itself, whose term is an
      ! exact zero in every sum (x_i - x_i = 0 and v_i - v_i = 0 multiply each of them; Pi_ii
      ! stays finite because d1 = eps_vis h^2 > 0, which pyexp.sph.Numerics requires): no
      ! scalar remainder loop, which cost 14 % of the pass
      n_padded = simd_pad * ((n_in + simd_pad - 1) / simd_pad)
      j_in(n_in + 1:n_padded) = ip
      n_pairs = n_pairs + n_in

      m11 = 0; m22 = 0; m33 = 0; m12 = 0; m13 = 0; m23 = 0
      a11 = 0; a12 = 0; a13 = 0; a21 = 0; a22 = 0; a23 = 0; a31 = 0; a32 = 0; a33 = 0
      ax = 0; ay = 0; az = 0; dui = 0
      !$omp simd reduction(+: m11, m22, m33, m12, m13, m23, a11, a12, a13, a21, a22, a23, &
      !$omp                   a31, a32, a33, ax, ay, az, dui) &
      !$omp private(j, dx1, dx2, dx3, r2, g, gw1, gw2, gw3, dv1, dv2, dv3, vol, mj, rhoj, vg, vdx, &
      !$omp         muij, pij, pfac, d1, d2, inv_d12, sj1, sj2, sj3, sj4, sj5, sj6)
      do c = 1, n_padded
        j = j_in(c)
        dx1 = xi(1) - rec(r_x, j)
        dx2 = xi(2) - rec(r_x + 1, j)
        dx3 = xi(3) - rec(r_x + 2, j)
        r2 = dx1 * dx1 + dx2 * dx2 + dx3 * dx3
        ! grad_i W_ij = g (x_i - x_j): kernel_grad_factor of module kernel written out, because
        ! calling a SIMD clone of it from here cost 7 % of the pass (A/B); tests/test_sph.py
        ! checks the pair force against the kernel module's gradient
        g = grad_norm * (exp(-r2 * inv_h2) - taper)                      ! Eq. (5), tapered
        gw1 = g * dx1
        gw2 = g * dx2
        gw3 = g * dx3
        dv1 = rec(r_v, j) - vi(1)
        dv2 = rec(r_v + 1, j) - vi(2)
        dv3 = rec(r_v + 2, j) - vi(3)
        vol = rec(r_vol, j)
        rhoj = rec(r_rho, j)
        mj = vol * rhoj                  ! m_j = V_j rho_j (to rounding): the record has no m
        ! Bonet-Lok moment sum_j V_j grad_i W (x) (x_j - x_i) (symmetric) and velocity-gradient
        ! sum_j V_j (v_j - v_i) (x) grad_i W
        vg = vol * g
        m11 = m11 - vg * dx1 * dx1
        m22 = m22 - vg * dx2 * dx2
        m33 = m33 - vg * dx3 * dx3
        m12 = m12 - vg * dx1 * dx2
        m13 = m13 - vg * dx1 * dx3
        m23 = m23 - vg * dx2 * dx3
        a11 = a11 + vol * dv1 * gw1
        a12 = a12 + vol * dv1 * gw2
        a13 = a13 + vol * dv1 * gw3
        a21 = a21 + vol * dv2 * gw1
        a22 = a22 + vol * dv2 * gw2
        a23 = a23 + vol * dv2 * gw3
        a31 = a31 + vol * dv3 * gw1
        a32 = a32 + vol * dv3 * gw2
        a33 = a33 + vol * dv3 * gw3
        ! Eq. (6): Pi_ij > 0 only for approaching pairs, (v_i - v_j) . (x_i - x_j) < 0; for the
        ! others mu_ij = 0 makes Pi_ij = 0 exactly, without a branch
        vdx = -(dv1 * dx1 + dv2 * dx2 + dv3 * dx3)
        ! mu_ij = h min(vdx, 0) / d1 and Pi_ij = (...) / d2 from one reciprocal of d1 d2 (a
        ! vector division costs as much as ten multiplications)
        d1 = r2 + eps_h2
        d2 = 0.5_dp * (rhoi + rhoj)
        inv_d12 = 1.0_dp / (d1 * d2)
        muij = h * min(vdx, 0.0_dp) * d2 * inv_d12                                       ! Eq. (6)
        pij = muij * (-alpha_vis * 0.5_dp * (csi + rec(r_cs, j)) + beta_vis * muij) * d1 * inv_d12 ! Eq. (6)
        pfac = pi_r + rec(r_p, j) + pij
        sj1 = rec(r_s, j)
        sj2 = rec(r_s + 1, j)
        sj3 = rec(r_s + 2, j)
        sj4 = rec(r_s + 3, j)
        sj5 = rec(r_s + 4, j)
        sj6 = rec(r_s + 5, j)
        ! Eq. (2), with the stress of
        ! Eq. (4), sigma / rho^2 = S / rho^2 - p / rho^2 (the records hold both parts)
        ax = ax + mj * ((si(1, 1) + sj1) * gw1 + (si(1, 2) + sj4) * gw2 + (si(1, 3) + sj5) * gw3 &
                        - pfac * gw1)
        ay = ay + mj * ((si(2, 1) + sj4) * gw1 + (si(2, 2) + sj2) * gw2 + (si(2, 3) + sj6) * gw3 &
                        - pfac * gw2)
        az = az + mj * ((si(3, 1) + sj5) * gw1 + (si(3, 2) + sj6) * gw2 + (si(3, 3) + sj3) * gw3 &
                        - pfac * gw3)
        dui = dui - 0.5_dp * mj * pfac * (dv1 * gw1 + dv2 * gw2 + dv3 * gw3)            ! Eq. (3)
      end do
      msum(:, 1) = [m11, m12, m13]
      msum(:, 2) = [m12, m22, m23]
      msum(:, 3) = [m13, m23, m33]
      asum(:, 1) = [a11, a21, a31]
      asum(:, 2) = [a12, a22, a32]
      asum(:, 3) = [a13, a23, a33]

      acc(:, i) = [ax, ay, az]
      drho(i) = -rhoi * (asum(1, 1) + asum(2, 2) + asum(3, 3))                     ! Eq. (1)
      ! deviatoric heating, (1/rho_i) S_i : A (si already holds S_i / rho_i^2)
      du(i) = dui + rhoi * sum(si * asum)                                          ! Eq. (3)

      call bonet_lok_inverse(msum, lmat, ok)                                       ! Eq. (11)
      if (.not. ok) n_fallback = n_fallback + 1
      grad = matmul(asum, lmat)               ! Eq. (11); L symmetric: A L^T = A L
      if (present(gradv)) gradv(:, :, i) = grad
      strain = 0.5_dp * (grad + transpose(grad))                                   ! Eq. (9)
      rot = 0.5_dp * (grad - transpose(grad))                                      ! Eq. (10)
      trace = strain(1, 1) + strain(2, 2) + strain(3, 3)
      shear = eos_shear_modulus(mat(i))
      call unpack_symmetric(s(:, i), si)      ! S_i itself for Hooke's law
      dsm = matmul(si, transpose(rot)) + matmul(rot, si)
      do a = 1, 3
        strain(a, a) = strain(a, a) - trace / 3.0_dp
      end do
      dsm = dsm + 2.0_dp * shear * strain                                          ! Eq. (8)
      ds(:, i) = [dsm(1, 1), dsm(2, 2), dsm(3, 3), dsm(1, 2), dsm(1, 3), dsm(2, 3)]
    end do
    !$omp end do
    deallocate(j_in, inside)
    !$omp end parallel
    call timer_add(t_sph_pairs, t0)
  end subroutine sph_derivatives

  !> EoS pressure p_intact and the damage-relieved p_d of Eq. (12) at the given state.
  subroutine sph_pressures(n, rho, u, mat, dmg3, p, p_intact)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: rho(n), u(n), dmg3(n)
    integer(i4), intent(in) :: mat(n)
    real(dp), intent(out) :: p(n), p_intact(n)
    real(dp) :: cs
    integer(i4) :: i
    !$omp parallel do default(none) schedule(static) private(cs) shared(n, mat, rho, u, p_intact, p, dmg3)
    do i = 1, n
      call eos_evaluate(mat(i), rho(i), u(i), p_intact(i), cs)
      p(i) = damage_relieved_pressure(p_intact(i), dmg3(i))        ! Eq. (12)
    end do
    !$omp end parallel do
  end subroutine sph_pressures

  pure subroutine unpack_symmetric(c, t)
    real(dp), intent(in) :: c(6)
    real(dp), intent(out) :: t(3, 3)
    t(1, 1) = c(1); t(2, 2) = c(2); t(3, 3) = c(3)
    t(1, 2) = c(4); t(2, 1) = c(4)
    t(1, 3) = c(5); t(3, 1) = c(5)
    t(2, 3) = c(6); t(3, 2) = c(6)
  end subroutine unpack_symmetric

  !> Inverse of the 3x3 correction sum, or the identity (ok = .false.) when it is singular or its
  !> Frobenius condition number exceeds bl_max_condition.
  pure subroutine bonet_lok_inverse(mm, inv, ok)
    real(dp), intent(in) :: mm(3, 3)
    real(dp), intent(out) :: inv(3, 3)
    logical, intent(out) :: ok
    real(dp) :: det, norm_m, norm_inv

    inv(1, 1) = mm(2, 2) * mm(3, 3) - mm(2, 3) * mm(3, 2)
    inv(1, 2) = mm(1, 3) * mm(3, 2) - mm(1, 2) * mm(3, 3)
    inv(1, 3) = mm(1, 2) * mm(2, 3) - mm(1, 3) * mm(2, 2)
    inv(2, 1) = mm(2, 3) * mm(3, 1) - mm(2, 1) * mm(3, 3)
    inv(2, 2) = mm(1, 1) * mm(3, 3) - mm(1, 3) * mm(3, 1)
    inv(2, 3) = mm(1, 3) * mm(2, 1) - mm(1, 1) * mm(2, 3)
    inv(3, 1) = mm(2, 1) * mm(3, 2) - mm(2, 2) * mm(3, 1)
    inv(3, 2) = mm(1, 2) * mm(3, 1) - mm(1, 1) * mm(3, 2)
    inv(3, 3) = mm(1, 1) * mm(2, 2) - mm(1, 2) * mm(2, 1)
    det = mm(1, 1) * inv(1, 1) + mm(1, 2) * inv(2, 1) + mm(1, 3) * inv(3, 1)
    norm_m = sqrt(sum(mm * mm))
    ok = abs(det) > 0.0_dp .and. bl_max_condition > 0.0_dp
    if (ok) then
      norm_inv = sqrt(sum(inv * inv)) / abs(det)
      ok = norm_m * norm_inv < bl_max_condition
    end if
    if (ok) then
      inv = inv / det
    else
      inv = 0.0_dp
      inv(1, 1) = 1.0_dp
      inv(2, 2) = 1.0_dp
      inv(3, 3) = 1.0_dp
    end if
  end subroutine bonet_lok_inverse

end module sph_solid
