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
!>
!> Pair precision (runtime parameter, Numerics.pair_precision): double (default) or single. In
!> single, the pair loop's arithmetic runs in real(sp) on a 32-bit copy of the records' non-position
!> fields (rec_sp), the separations x_i - x_j are formed in double from the double positions and
!> then rounded, and the 19 sums accumulate in single too (accumulating them in double was
!> measured 4-6 % slower than the double loop: the converted terms and the double accumulators
!> of twice as many lanes spill; docs/performance.md); everything outside the pair loop (the EoS,
!> the Bonet-Lok inverse, Hooke's law, the integration) stays double. The loop is one text,
!> fortran/sph_pair_sums.inc, included twice with the two kinds.
!>
!> Stress force (runtime parameter, Numerics.stress_force): "paper" (default) is Eq. (2) as
!> written above, whose deviatoric part m_j (S_i/rho_i^2 + S_j/rho_j^2) . grad_i W_ij is not
!> central, so that it conserves angular momentum only to the discretisation error. "corrected"
!> replaces that deviatoric part (pressure and Pi_ij stay as in Eq. 2: they are central) by the
!> volume form with the Bonet-Lok-corrected gradient (Bonet & Lok 1999, CMAME 174, 223, Sect. 4):
!>   a_i^S  = (1/rho_i) sum_j V_j (T_i + T_j) . grad_i W_ij,   T_i = S_i L_i,  V_j = m_j / rho_j
!>   du_i^S = (1/rho_i) S_i : (A_i L_i),   A_i = sum_j V_j (v_j - v_i) (x) grad_i W_ij
!> with L_i of Eq. (11) (L_i = I where it falls back). Why it is exact, writing g_ij = grad_i W_ij
!> = -g_ji and m_i / rho_i = V_i:
!>   linear momentum: sum_i m_i a_i^S = sum_ij V_i V_j (T_i + T_j) g_ij, antisymmetric in i, j: 0;
!>   torque: sum_i x_i x m_i a_i^S = sum_i V_i sum_j V_j (x_i - x_j) x (T_i g_ij) (symmetrising
!>     over i, j and swapping the T_j half), whose component a is
!>     -sum_i V_i eps_abc (T_i M_i)_cb with M_i = sum_j V_j g_ij (x) (x_j - x_i) = L_i^-1, i.e.
!>     -sum_i V_i eps_abc (S_i)_cb = 0 for symmetric S_i (where L_i = I it is -V_i eps:(S_i M_i),
!>     not zero: the fallback particles are the only torque left);
!>   energy: sum_i m_i v_i . a_i^S = sum_i V_i sum_j V_j (v_i - v_j) . (T_i g_ij) (same steps)
!>     = -sum_i V_i (S_i L_i) : A_i = -sum_i V_i S_i : (A_i L_i^T), and L_i is symmetric, so it
!>     is -sum_i m_i du_i^S exactly, for any densities (the paper's (1/rho_i) S_i : A_i pairs
!>     exactly with Eq. 2 only where rho_i = rho_j).
!> It needs L_j of every neighbour, so it runs two passes over the lists: the first stores L_i
!> and T_i of all particles (rec_c), the second sums the pairs (pair_sums_corrected). It has a
!> double-precision loop only (with it the single one is not used; pyexp.sph refuses the pair).
!> L_i, with eigenvalues up to 2-3 in a body's outer shell, now enters the force as well as the
!> strain rate: the breathing elastic sphere is stable with it only up to a Courant number of
!> ~0.5 (0.70 with "paper"; measured in pyexp.sph.Numerics' docstring).
module sph_solid
  use kinds, only: sp, dp, i4, i8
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
  logical, save :: pair_single = .false.      ! Numerics.pair_precision == "single"
  logical, save :: stress_corrected = .false. ! Numerics.stress_force == "corrected"

  ! per-particle quantities computed once per evaluation, not once per pair, and gathered into
  ! the space-filling order of the neighbour lists (index = position, module neighbours)
  ! as one record of 16 reals (128 bytes, two cache lines) per particle: a neighbour's data
  ! arrive in two lines instead of one line from each of eight arrays
  integer(i4), parameter :: r_x = 1, r_v = 4, r_vol = 7, r_rho = 8, r_cs = 9, r_p = 10, r_s = 11
  integer(i4), parameter :: record_size = 16
  !> x (3), v (3), volume m / rho, rho, c_s, p / rho^2, S / rho^2 (6)
  real(dp), allocatable, save :: rec(:, :)
  ! pair_precision "single": the non-position fields once more in 32 bits (64 bytes, one cache
  ! line, per particle; allocated only when used): v (3), volume, rho, c_s, p / rho^2, S / rho^2
  integer(i4), parameter :: q_v = 1, q_vol = 4, q_rho = 5, q_cs = 6, q_p = 7, q_s = 8
  integer(i4), parameter :: record_size_sp = 16
  real(sp), allocatable, save :: rec_sp(:, :)
  ! the pair loop's trip count is padded to a multiple of this: 8 doubles fill an AVX-512
  ! vector (and two AVX2 vectors), so the vectorised loop has no scalar remainder; 16 singles
  ! in the single-precision loop
  integer(i4), parameter :: simd_pad = 8, simd_pad_sp = 16
  ! stress_force "corrected" only (allocated only when used): per particle, by position,
  ! T = S L (9, column-major) and L (6: xx, yy, zz, xy, xz, yz), padded to 16 reals
  integer(i4), parameter :: c_t = 1, c_l = 10, record_size_c = 16
  real(dp), allocatable, save :: rec_c(:, :)

contains

  !> single_pairs: the pair loop in single precision; corrected_stress: the stress force
  !> "corrected" (see the module header), which has a double loop only and so overrides
  !> single_pairs.
  subroutine sph_set_parameters(alpha, beta, eps, max_condition, single_pairs, corrected_stress)
    real(dp), intent(in) :: alpha, beta, eps, max_condition
    logical, intent(in) :: single_pairs, corrected_stress
    alpha_vis = alpha
    beta_vis = beta
    eps_vis = eps
    bl_max_condition = max_condition
    stress_corrected = corrected_stress
    pair_single = single_pairs .and. .not. corrected_stress
    if (.not. pair_single .and. allocated(rec_sp)) deallocate(rec_sp)
    if (.not. stress_corrected .and. allocated(rec_c)) deallocate(rec_c)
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

    real(dp) :: rsup2, xi(3), q_sup, taper, norm_c, inv_h2, grad_norm
    real(dp) :: eps_h2, dx1, dx2, dx3
    real(dp) :: rhoi, si(3, 3), sums(19)
    real(dp) :: msum(3, 3), asum(3, 3), lmat(3, 3), grad(3, 3), strain(3, 3), rot(3, 3)
    real(dp) :: dsm(3, 3), trace, shear
    integer(i4) :: i, ip, j, k, k0, a, n_in, n_list, n_padded, max_list, pad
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
    if (allocated(rec_sp)) then
      if (size(rec_sp, 2) /= n .or. .not. pair_single) deallocate(rec_sp)
    end if
    if (pair_single .and. .not. allocated(rec_sp)) then
      allocate(rec_sp(record_size_sp, n), stat=stat)
      if (stat /= 0) then
        ierr = err_allocation
        return
      end if
    end if
    !$omp parallel do default(none) schedule(static) private(i) &
    !$omp   shared(n, nbr_order, mat, rho, u, p_intact, cs, p, dmg3, rec, x, v, m, s, &
    !$omp          pair_single, rec_sp)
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
      ! the 32-bit copy in the same parallel loop: on this shared host a parallel region of
      ! its own cost more than the copy
      if (pair_single) then
        rec_sp(q_v:q_v + 2, ip) = real(rec(r_v:r_v + 2, ip), sp)
        rec_sp(q_vol, ip) = real(rec(r_vol, ip), sp)
        rec_sp(q_rho, ip) = real(rec(r_rho, ip), sp)
        rec_sp(q_cs, ip) = real(rec(r_cs, ip), sp)
        rec_sp(q_p, ip) = real(rec(r_p, ip), sp)
        rec_sp(q_s:q_s + 5, ip) = real(rec(r_s:r_s + 5, ip), sp)
        rec_sp(q_s + 6:, ip) = 0
      end if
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
    if (stress_corrected) then
      call corrected_derivatives(n, max_list, rsup2, h, inv_h2, grad_norm, taper, eps_h2, mat, s, &
                                 acc, drho, du, ds, n_fallback, n_pairs, ierr, gradv)
      call timer_add(t_sph_pairs, t0)
      return
    end if

    ! default(none): every variable of the pair pass is named here, so a temporary added to the
    ! loop without a clause is a compile error instead of a race
    !$omp parallel default(none) &
    !$omp   shared(n, max_list, nbr_order, nbr_start, nbr_list, rec, rec_sp, rsup2, inv_h2, &
    !$omp          grad_norm, taper, eps_h2, h, acc, drho, du, ds, gradv, mat, s, &
    !$omp          n_fallback, n_pairs, pair_single) &
    !$omp   private(j_in, inside, k0, n_list, n_padded, pad, xi, rhoi, si, sums, &
    !$omp   dx1, dx2, dx3, n_in, msum, asum, lmat, grad, strain, rot, dsm, trace, shear, &
    !$omp   i, j, k, a, ok)
    ! room for the longest list and its padding (the compress stores before it counts)
    allocate(j_in(max_list + simd_pad_sp), inside(max_list))
    !$omp do schedule(dynamic, 128) reduction(+:n_fallback, n_pairs)
    do ip = 1, n
      i = nbr_order(ip)
      xi = rec(r_x:r_x + 2, ip)
      rhoi = rec(r_rho, ip)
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
      pad = merge(simd_pad_sp, simd_pad, pair_single)
      n_padded = pad * ((n_in + pad - 1) / pad)
      j_in(n_in + 1:n_padded) = ip
      n_pairs = n_pairs + n_in

      if (pair_single) then
        call pair_sums_sp(n_padded, j_in, rec, rec_sp, xi, rec_sp(q_v:q_v + 2, ip), &
                          rec_sp(q_rho, ip), rec_sp(q_cs, ip), rec_sp(q_p, ip), &
                          rec_sp(q_s:q_s + 5, ip), h, inv_h2, grad_norm, taper, eps_h2, sums)
      else
        call pair_sums_dp(n_padded, j_in, rec, rec, xi, rec(r_v:r_v + 2, ip), rec(r_rho, ip), &
                          rec(r_cs, ip), rec(r_p, ip), rec(r_s:r_s + 5, ip), h, inv_h2, &
                          grad_norm, taper, eps_h2, sums)
      end if
      ! sums: m11 m22 m33 m12 m13 m23, a11 a12 a13 a21 a22 a23 a31 a32 a33, ax ay az, du
      msum(:, 1) = [sums(1), sums(4), sums(5)]
      msum(:, 2) = [sums(4), sums(2), sums(6)]
      msum(:, 3) = [sums(5), sums(6), sums(3)]
      asum(:, 1) = [sums(7), sums(10), sums(13)]
      asum(:, 2) = [sums(8), sums(11), sums(14)]
      asum(:, 3) = [sums(9), sums(12), sums(15)]

      acc(:, i) = sums(16:18)
      drho(i) = -rhoi * (asum(1, 1) + asum(2, 2) + asum(3, 3))                     ! Eq. (1)
      ! deviatoric heating, (1/rho_i) S_i : A (si already holds S_i / rho_i^2)
      du(i) = sums(19) + rhoi * sum(si * asum)                                     ! Eq. (3)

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

  !> The derivatives with the stress force "corrected" (module header), from the records rec
  !> that sph_derivatives has gathered: pass 1 stores L_i and T_i = S_i L_i of every particle in
  !> rec_c, pass 2 sums the pairs with the neighbours' T_j (pair_sums_corrected). The velocity
  !> gradient, Hooke's law, drho and the pressure and viscosity terms are those of the default
  !> pass; what differs is the deviatoric force and its heating S_i : (A_i L_i) / rho_i. The
  !> default pass is left as it is (not shared with this one) so that it stays bit for bit and as
  !> fast as measured. ierr: err_allocation when rec_c cannot be allocated.
  subroutine corrected_derivatives(n, max_list, rsup2, h, inv_h2, grad_norm, taper, eps_h2, mat, &
                                   s, acc, drho, du, ds, n_fallback, n_pairs, ierr, gradv)
    integer(i4), intent(in) :: n, max_list, mat(n)
    real(dp), intent(in) :: rsup2, h, inv_h2, grad_norm, taper, eps_h2, s(6, n)
    real(dp), intent(out) :: acc(3, n), drho(n), du(n), ds(6, n)
    integer(i4), intent(out) :: n_fallback
    integer(i8), intent(out) :: n_pairs
    integer(i4), intent(out) :: ierr
    real(dp), intent(out), optional :: gradv(3, 3, n)

    real(dp) :: xi(3), rhoi, si(3, 3), msum(3, 3), lmat(3, 3), asum(3, 3)
    real(dp) :: grad(3, 3), sums(13)
    integer(i4) :: i, ip, n_in, n_padded
    integer(i4), allocatable :: j_in(:), inside(:)
    logical :: ok
    integer :: stat

    ierr = err_none
    n_fallback = 0
    n_pairs = 0
    if (allocated(rec_c)) then
      if (size(rec_c, 2) /= n) deallocate(rec_c)
    end if
    if (.not. allocated(rec_c)) then
      allocate(rec_c(record_size_c, n), stat=stat)
      if (stat /= 0) then
        ierr = err_allocation
        return
      end if
    end if

    !$omp parallel default(none) &
    !$omp   shared(n, max_list, nbr_order, rec, rec_c, rsup2, h, inv_h2, grad_norm, taper, eps_h2, &
    !$omp          mat, s, acc, drho, du, ds, gradv, n_fallback, n_pairs) &
    !$omp   private(j_in, inside, xi, rhoi, si, msum, lmat, asum, grad, sums, i, ip, n_in, &
    !$omp           n_padded, ok)
    allocate(j_in(max_list + simd_pad), inside(max_list))
    ! pass 1: L_i (Eq. 11) and T_i = S_i L_i
    !$omp do schedule(dynamic, 128) reduction(+:n_fallback)
    do ip = 1, n
      i = nbr_order(ip)
      xi = rec(r_x:r_x + 2, ip)
      call support_indices(ip, xi, rsup2, inside, j_in, n_in, n_padded)
      call moment_sums(n_padded, j_in, xi, inv_h2, grad_norm, taper, msum)
      call corrected_record(msum, s(:, i), rec_c(:, ip), ok)
      if (.not. ok) n_fallback = n_fallback + 1
    end do
    !$omp end do
    ! (the end of the loop is a barrier: every T_j is stored before pass 2 reads it)
    !$omp do schedule(dynamic, 128) reduction(+:n_pairs)
    do ip = 1, n
      i = nbr_order(ip)
      xi = rec(r_x:r_x + 2, ip)
      rhoi = rec(r_rho, ip)
      call support_indices(ip, xi, rsup2, inside, j_in, n_in, n_padded)
      n_pairs = n_pairs + n_in
      call pair_sums_corrected(n_padded, j_in, ip, xi, h, inv_h2, grad_norm, taper, eps_h2, sums)
      ! sums: a11 a12 a13 a21 a22 a23 a31 a32 a33, ax ay az, du
      asum = transpose(reshape(sums(1:9), [3, 3]))
      call unpack_symmetric(rec_c(c_l:c_l + 5, ip), lmat)
      grad = matmul(asum, lmat)                ! Eq. (11); L symmetric: A L^T = A L
      if (present(gradv)) gradv(:, :, i) = grad
      acc(:, i) = sums(10:12)
      drho(i) = -rhoi * (asum(1, 1) + asum(2, 2) + asum(3, 3))                     ! Eq. (1)
      call unpack_symmetric(s(:, i), si)
      ! the heating that pairs exactly with the corrected force: (1/rho_i) S_i : (A_i L_i)
      du(i) = sums(13) + sum(si * grad) / rhoi
      call stress_rate(grad, si, eos_shear_modulus(mat(i)), ds(:, i))
    end do
    !$omp end do
    deallocate(j_in, inside)
    !$omp end parallel
  end subroutine corrected_derivatives

  !> The entries of position ip's list inside the kernel support, picked and padded as the default
  !> pass of sph_derivatives does it (see there why: the order of the sums stays the same
  !> whenever the lists are built, so restarts stay bit for bit), with ip itself as the padding.
  subroutine support_indices(ip, xi, rsup2, inside, j_in, n_in, n_padded)
    integer(i4), intent(in) :: ip
    real(dp), intent(in) :: xi(3), rsup2
    integer(i4), intent(out) :: inside(*), j_in(*), n_in, n_padded
    integer(i4) :: k, k0, n_list, j
    real(dp) :: dx1, dx2, dx3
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
    n_padded = simd_pad * ((n_in + simd_pad - 1) / simd_pad)
    j_in(n_in + 1:n_padded) = ip
  end subroutine support_indices

  !> The Bonet-Lok moment M_i = sum_j V_j grad_i W_ij (x) (x_j - x_i) of Eq. (11) (symmetric),
  !> with the same terms as the default pair loop (fortran/sph_pair_sums.inc).
  subroutine moment_sums(n_padded, j_in, xi, inv_h2, grad_norm, taper, msum)
    integer(i4), intent(in) :: n_padded, j_in(n_padded)
    real(dp), intent(in) :: xi(3), inv_h2, grad_norm, taper
    real(dp), intent(out) :: msum(3, 3)
    real(dp) :: dx1, dx2, dx3, g, vg, m11, m22, m33, m12, m13, m23
    integer(i4) :: c, j
    m11 = 0; m22 = 0; m33 = 0; m12 = 0; m13 = 0; m23 = 0
    !$omp simd reduction(+: m11, m22, m33, m12, m13, m23) private(j, dx1, dx2, dx3, g, vg)
    do c = 1, n_padded
      j = j_in(c)
      dx1 = xi(1) - rec(r_x, j)
      dx2 = xi(2) - rec(r_x + 1, j)
      dx3 = xi(3) - rec(r_x + 2, j)
      g = grad_norm * (exp(-(dx1 * dx1 + dx2 * dx2 + dx3 * dx3) * inv_h2) - taper)   ! Eq. (5)
      vg = rec(r_vol, j) * g
      m11 = m11 - vg * dx1 * dx1
      m22 = m22 - vg * dx2 * dx2
      m33 = m33 - vg * dx3 * dx3
      m12 = m12 - vg * dx1 * dx2
      m13 = m13 - vg * dx1 * dx3
      m23 = m23 - vg * dx2 * dx3
    end do
    msum(:, 1) = [m11, m12, m13]
    msum(:, 2) = [m12, m22, m23]
    msum(:, 3) = [m13, m23, m33]
  end subroutine moment_sums

  !> One particle's 13 sums of the stress force "corrected" over its neighbours (double only):
  !> the velocity-gradient sum A_i (9), the acceleration (3) and the heating by pressure and
  !> viscosity (1). Pressure and Pi_ij are the terms of Eq. (2) and (3) as in
  !> fortran/sph_pair_sums.inc; the deviatoric force is (1/rho_i) V_j (T_i + T_j) . grad_i W_ij.
  !> ip: particle i's position (its records rec(:, ip) and rec_c(:, ip)).
  subroutine pair_sums_corrected(n_padded, j_in, ip, xi, h, inv_h2, grad_norm, taper, eps_h2, &
                                 sums)
    integer(i4), intent(in) :: n_padded, j_in(n_padded), ip
    real(dp), intent(in) :: xi(3), h, inv_h2, grad_norm, taper, eps_h2
    real(dp), intent(out) :: sums(13)
    real(dp) :: dx1, dx2, dx3, dv1, dv2, dv3, gw1, gw2, gw3, r2, g, vol, mj, rhoj, vr
    real(dp) :: vdx, muij, pij, pfac, d1, d2, inv_d12
    real(dp) :: t11, t21, t31, t12, t22, t32, t13, t23, t33
    real(dp) :: ti11, ti21, ti31, ti12, ti22, ti32, ti13, ti23, ti33
    real(dp) :: vi(3), rhoi, inv_rhoi, csi, pi_r
    real(dp) :: a11, a12, a13, a21, a22, a23, a31, a32, a33, ax, ay, az, dui
    integer(i4) :: c, j

    vi = rec(r_v:r_v + 2, ip)
    rhoi = rec(r_rho, ip)
    inv_rhoi = 1.0_dp / rhoi
    csi = rec(r_cs, ip)
    pi_r = rec(r_p, ip)
    ti11 = rec_c(c_t, ip); ti21 = rec_c(c_t + 1, ip); ti31 = rec_c(c_t + 2, ip)
    ti12 = rec_c(c_t + 3, ip); ti22 = rec_c(c_t + 4, ip); ti32 = rec_c(c_t + 5, ip)
    ti13 = rec_c(c_t + 6, ip); ti23 = rec_c(c_t + 7, ip); ti33 = rec_c(c_t + 8, ip)

    a11 = 0; a12 = 0; a13 = 0; a21 = 0; a22 = 0; a23 = 0; a31 = 0; a32 = 0; a33 = 0
    ax = 0; ay = 0; az = 0; dui = 0
    !$omp simd reduction(+: a11, a12, a13, a21, a22, a23, a31, a32, a33, ax, ay, az, dui) &
    !$omp private(j, dx1, dx2, dx3, r2, g, gw1, gw2, gw3, dv1, dv2, dv3, vol, mj, rhoj, vr, vdx, &
    !$omp         muij, pij, pfac, d1, d2, inv_d12, t11, t21, t31, t12, t22, t32, t13, t23, t33)
    do c = 1, n_padded
      j = j_in(c)
      dx1 = xi(1) - rec(r_x, j)
      dx2 = xi(2) - rec(r_x + 1, j)
      dx3 = xi(3) - rec(r_x + 2, j)
      r2 = dx1 * dx1 + dx2 * dx2 + dx3 * dx3
      g = grad_norm * (exp(-r2 * inv_h2) - taper)                         ! Eq. (5), tapered
      gw1 = g * dx1
      gw2 = g * dx2
      gw3 = g * dx3
      dv1 = rec(r_v, j) - vi(1)
      dv2 = rec(r_v + 1, j) - vi(2)
      dv3 = rec(r_v + 2, j) - vi(3)
      vol = rec(r_vol, j)
      rhoj = rec(r_rho, j)
      mj = vol * rhoj
      a11 = a11 + vol * dv1 * gw1
      a12 = a12 + vol * dv1 * gw2
      a13 = a13 + vol * dv1 * gw3
      a21 = a21 + vol * dv2 * gw1
      a22 = a22 + vol * dv2 * gw2
      a23 = a23 + vol * dv2 * gw3
      a31 = a31 + vol * dv3 * gw1
      a32 = a32 + vol * dv3 * gw2
      a33 = a33 + vol * dv3 * gw3
      vdx = -(dv1 * dx1 + dv2 * dx2 + dv3 * dx3)
      d1 = r2 + eps_h2
      d2 = 0.5_dp * (rhoi + rhoj)
      inv_d12 = 1.0_dp / (d1 * d2)
      muij = h * min(vdx, 0.0_dp) * d2 * inv_d12                                       ! Eq. (6)
      pij = muij * (-alpha_vis * 0.5_dp * (csi + rec(r_cs, j)) + beta_vis * muij) * d1 * inv_d12
      pfac = pi_r + rec(r_p, j) + pij
      ! T_i + T_j, T = S L (column-major in rec_c)
      t11 = ti11 + rec_c(c_t, j); t21 = ti21 + rec_c(c_t + 1, j); t31 = ti31 + rec_c(c_t + 2, j)
      t12 = ti12 + rec_c(c_t + 3, j); t22 = ti22 + rec_c(c_t + 4, j)
      t32 = ti32 + rec_c(c_t + 5, j); t13 = ti13 + rec_c(c_t + 6, j)
      t23 = ti23 + rec_c(c_t + 7, j); t33 = ti33 + rec_c(c_t + 8, j)
      vr = vol * inv_rhoi
      ! deviatoric part in the volume form with the corrected gradient, pressure and Pi_ij as in
      ! Eq. (2)
      ax = ax + vr * (t11 * gw1 + t12 * gw2 + t13 * gw3) - mj * pfac * gw1
      ay = ay + vr * (t21 * gw1 + t22 * gw2 + t23 * gw3) - mj * pfac * gw2
      az = az + vr * (t31 * gw1 + t32 * gw2 + t33 * gw3) - mj * pfac * gw3
      dui = dui - 0.5_dp * mj * pfac * (dv1 * gw1 + dv2 * gw2 + dv3 * gw3)            ! Eq. (3)
    end do
    sums = [a11, a12, a13, a21, a22, a23, a31, a32, a33, ax, ay, az, dui]
  end subroutine pair_sums_corrected

  !> Hooke's law with the Jaumann terms, Eqs. (8)-(10), from the corrected velocity gradient:
  !> the same arithmetic as the default pass of sph_derivatives (which keeps its own copy).
  pure subroutine stress_rate(grad, si, shear, ds_i)
    real(dp), intent(in) :: grad(3, 3), si(3, 3), shear
    real(dp), intent(out) :: ds_i(6)
    real(dp) :: strain(3, 3), rot(3, 3), dsm(3, 3), trace
    integer(i4) :: a
    strain = 0.5_dp * (grad + transpose(grad))                                     ! Eq. (9)
    rot = 0.5_dp * (grad - transpose(grad))                                        ! Eq. (10)
    trace = strain(1, 1) + strain(2, 2) + strain(3, 3)
    dsm = matmul(si, transpose(rot)) + matmul(rot, si)
    do a = 1, 3
      strain(a, a) = strain(a, a) - trace / 3.0_dp
    end do
    dsm = dsm + 2.0_dp * shear * strain                                            ! Eq. (8)
    ds_i = [dsm(1, 1), dsm(2, 2), dsm(3, 3), dsm(1, 2), dsm(1, 3), dsm(2, 3)]
  end subroutine stress_rate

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

  !> The pair loop in double precision (the default; see fortran/sph_pair_sums.inc). xr and qr
  !> are both the record rec.
  subroutine pair_sums_dp(n_padded, j_in, xr, qr, xi, vi, rhoi, csi, pi_r, s_i, h, inv_h2, &
                          grad_norm, taper, eps_h2, sums)
    integer, parameter :: wp = dp, ap = dp
    integer(i4), intent(in) :: n_padded, j_in(n_padded)
    real(dp), intent(in) :: xr(record_size, *), qr(record_size, *), xi(3)
    real(wp), intent(in) :: vi(3), rhoi, csi, pi_r, s_i(6)
    real(dp), intent(in) :: h, inv_h2, grad_norm, taper, eps_h2
    real(dp), intent(out) :: sums(19)
    integer(i4), parameter :: q_v = r_v, q_vol = r_vol, q_rho = r_rho, q_cs = r_cs, q_p = r_p, &
                              q_s = r_s
    include 'sph_pair_sums.inc'
  end subroutine pair_sums_dp

  !> The pair loop in single precision, accumulated in single (pair_precision "single"): qr is
  !> rec_sp; the positions still come from the double record xr, the separations are formed in
  !> double. Single accumulators: with double ones this path was slower than double itself.
  subroutine pair_sums_sp(n_padded, j_in, xr, qr, xi, vi, rhoi, csi, pi_r, s_i, h, inv_h2, &
                          grad_norm, taper, eps_h2, sums)
    integer, parameter :: wp = sp, ap = sp
    integer(i4), intent(in) :: n_padded, j_in(n_padded)
    real(dp), intent(in) :: xr(record_size, *), xi(3)
    real(sp), intent(in) :: qr(record_size_sp, *)
    real(wp), intent(in) :: vi(3), rhoi, csi, pi_r, s_i(6)
    real(dp), intent(in) :: h, inv_h2, grad_norm, taper, eps_h2
    real(dp), intent(out) :: sums(19)
    include 'sph_pair_sums.inc'
  end subroutine pair_sums_sp

  pure subroutine unpack_symmetric(c, t)
    real(dp), intent(in) :: c(6)
    real(dp), intent(out) :: t(3, 3)
    t(1, 1) = c(1); t(2, 2) = c(2); t(3, 3) = c(3)
    t(1, 2) = c(4); t(2, 1) = c(4)
    t(1, 3) = c(5); t(3, 1) = c(5)
    t(2, 3) = c(6); t(3, 2) = c(6)
  end subroutine unpack_symmetric

  !> Inverse of the 3x3 correction sum, or the identity (ok = .false.) when it is singular or its
  !> Frobenius condition number exceeds bl_max_condition (the default pass's copy; see
  !> fortran/sph_bonet_lok_inverse.inc).
  pure subroutine bonet_lok_inverse(mm, inv, ok)
    real(dp), intent(in) :: mm(3, 3)
    real(dp), intent(out) :: inv(3, 3)
    logical, intent(out) :: ok
    include 'sph_bonet_lok_inverse.inc'
  end subroutine bonet_lok_inverse

  !> Pass 1 of the stress force "corrected" for one particle: from its Bonet-Lok moment mm, L
  !> (Eq. 11, or the identity where ok = .false.) and T = S L with its deviatoric stress s_i
  !> (6 components), packed into its record rec_c (c_t: T column-major, c_l: L). The inverse is
  !> the text of bonet_lok_inverse (fortran/sph_bonet_lok_inverse.inc, which says why it is not
  !> a call of it).
  pure subroutine corrected_record(mm, s_i, record, ok)
    real(dp), intent(in) :: mm(3, 3), s_i(6)
    real(dp), intent(out) :: record(record_size_c)
    logical, intent(out) :: ok
    real(dp) :: inv(3, 3), si(3, 3)
    include 'sph_bonet_lok_inverse.inc'
    call unpack_symmetric(s_i, si)
    record(c_t:c_t + 8) = reshape(matmul(si, inv), [9])
    record(c_l:c_l + 5) = [inv(1, 1), inv(2, 2), inv(3, 3), inv(1, 2), inv(1, 3), inv(2, 3)]
    record(c_l + 6:) = 0
  end subroutine corrected_record

end module sph_solid
