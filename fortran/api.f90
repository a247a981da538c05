!> The flat-array entry points wrapped by f2py into pyexp._kernels (DESIGN.md "api").
!> Only intrinsic types and explicit-shape arrays cross this boundary; every size is its own
!> argument. State arrays are intent(inout) so that f2py refuses (instead of copying) an array of
!> the wrong type or memory order: Python owns the state and Fortran updates it in place.
!> Layout (Fortran view of C-ordered numpy arrays): x, v, acc (3, n); s, ds (6, n) with components
!> xx, yy, zz, xy, xz, yz; material ids 1-based (1 .. max_materials).
!> Errors: entry points that can fail return ierr, a code of module errors (0 = none); they never
!> stop the program (pyexp.sph raises KernelError for a code).
!> Sizes that Python mirrors (the material slots, the timer slots and their names, the lengths
!> of the statistics arrays, the error codes) are returned by kernel_layout and phase_name, and
!> pyexp.sph checks its own tables against them when it loads the extension. The statistics
!> arrays are declared with literal lengths (f2py cannot size an array by a named constant); the
!> n_*_stats constants below are those lengths, and tests/test_fortran_boundary.py checks that
!> the arrays returned have them.
module api
  use kinds, only: dp, i4, i8
  use omp_lib, only: omp_get_max_threads, omp_get_num_threads, omp_set_num_threads
  use errors, only: err_none, n_errors
  use kernel, only: kernel_support, kernel_set_support, kernel_w, kernel_grad_factor, kernel_enclosed_fraction, &
                    kernel_constants
  use eos_tillotson, only: max_materials, n_material_values, tillotson_material, &
                           tillotson_parameters, tillotson_evaluate, eos_set_material, &
                           eos_evaluate, eos_material_values
  use neighbours, only: nbr_build, nbr_update, nbr_invalidate, nbr_start, nbr_list, nbr_order, &
                        nbr_rank, nbr_total, nbr_set_entry_limit
  use sph_solid, only: sph_set_parameters, sph_derivatives
  use damage, only: damage_set_material, damage_set_parameters, damage_relieved_pressure
  use relaxation, only: relax_periodic
  use plasticity, only: plasticity_set_material, yield_return, yield_strength
  use integrator, only: integrator_set_parameters, integrator_set_gravity, integrator_set_boundary, &
                        integrator_gravity_on, integrator_derivatives, &
                        integrator_advance, integrator_gravity
  use impact_speeds, only: pair_speeds
  use timers, only: timer_seconds, timer_reset, n_timers, timer_names
  use gravity_tree, only: gravity_set_parameters, gravity_tree_accelerations, gravity_direct, &
                          gravity_softening, gravity_tree_stats, gravity_tree_seconds
  implicit none
  private
  public :: set_threads, thread_report, kernel_layout, phase_name, set_kernel_support, &
            kernel_values, set_material, material_values, set_numerics, eos, eos_parameters, &
            relieved_pressure, derivatives, advance, velocity_gradient, build_neighbours, &
            get_neighbours, invalidate_neighbours, set_neighbour_entry_limit, get_phase_seconds, &
            clear_phase_seconds, set_gravity, gravity, gravity_softening_values, set_strength, &
            set_fracture, set_boundary, apply_yield, relax_periodic_steps, impact_pair_speeds

  ! lengths of the stats arrays of derivatives, advance and gravity (see the header)
  integer(i4), parameter :: n_derivative_stats = 3
  integer(i4), parameter :: n_advance_stats = 5
  integer(i4), parameter :: n_gravity_stats = 4

contains

  !> The sizes Python mirrors: material slots, timer slots, the lengths of the statistics arrays
  !> of derivatives, advance and gravity, the largest error code, the reals of a material record.
  subroutine kernel_layout(n_material_slots, n_timer_slots, derivative_stats, advance_stats, &
                           gravity_stats, error_codes, material_record)
    integer(i4), intent(out) :: n_material_slots, n_timer_slots, derivative_stats, advance_stats
    integer(i4), intent(out) :: gravity_stats, error_codes, material_record
    n_material_slots = max_materials
    n_timer_slots = n_timers
    derivative_stats = n_derivative_stats
    advance_stats = n_advance_stats
    gravity_stats = n_gravity_stats
    error_codes = n_errors
    material_record = n_material_values
  end subroutine kernel_layout

  !> The name of timer slot (1 .. n_timers; blank outside) as character codes, blank-padded: an
  !> integer array rather than a character argument, whose f2py wrapper does not compile
  !> without a warning.
  subroutine phase_name(slot, codes)
    integer(i4), intent(in) :: slot
    integer(i4), intent(out) :: codes(16)
    character(len=16) :: name
    integer(i4) :: k
    name = ''
    if (slot >= 1 .and. slot <= n_timers) name = timer_names(slot)
    do k = 1, len(name)
      codes(k) = ichar(name(k:k))
    end do
  end subroutine phase_name

  subroutine set_threads(nthreads)
    integer(i4), intent(in) :: nthreads
    call omp_set_num_threads(nthreads)
  end subroutine set_threads

  !> max_threads: what OpenMP would use; team_size: threads actually seen inside a parallel region.
  subroutine thread_report(max_threads, team_size)
    integer(i4), intent(out) :: max_threads, team_size
    max_threads = omp_get_max_threads()
    team_size = 0
    !$omp parallel default(none) shared(team_size)
    !$omp master
    team_size = omp_get_num_threads()
    !$omp end master
    !$omp end parallel
  end subroutine thread_report

  subroutine set_kernel_support(q_max)
    real(dp), intent(in) :: q_max
    ! no need to invalidate the lists: nbr_update rebuilds them when the support outgrows them
    call kernel_set_support(q_max)
  end subroutine set_kernel_support

  !> W (m^-3), the gradient factor (1/r) dW/dr (m^-5) and the enclosed-mass fraction at radii r.
  subroutine kernel_values(n, r, h, w, grad_factor, enclosed)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: r(n), h
    real(dp), intent(out) :: w(n), grad_factor(n), enclosed(n)
    w = kernel_w(r * r, h)
    grad_factor = kernel_grad_factor(r * r, h)
    enclosed = kernel_enclosed_fraction(r, h)
  end subroutine kernel_values

  subroutine set_material(imat, rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                          shear_modulus, rho_min_cold, cs_min_fraction)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta
    real(dp), intent(in) :: shear_modulus, rho_min_cold, cs_min_fraction
    call eos_set_material(imat, rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                          shear_modulus, rho_min_cold, cs_min_fraction)
  end subroutine set_material

  !> The EoS record of table slot imat (the order of module eos_tillotson's tillotson_material).
  subroutine material_values(imat, values)
    integer(i4), intent(in) :: imat
    real(dp), intent(out) :: values(13)
    values = eos_material_values(imat)
  end subroutine material_values

  !> cfl_longitudinal: 1 to use the P-wave speed in the time step (see integrator), 0 the bulk one.
  !> pair_single: 1 for the single-precision pair loop of sph_solid (Numerics.pair_precision
  !> "single"), 0 for double (the default).
  !> stress_corrected: 1 for the angular-momentum-conserving stress force of sph_solid
  !> (Numerics.stress_force "corrected"), 0 for Eq. (2) as the paper writes it (the default).
  !> cfl_interacting: 1 to leave particles without neighbours out of the time step (see
  !> integrator; Numerics.cfl_particles "interacting"), 0 to count all (the default).
  subroutine set_numerics(alpha_vis, beta_vis, eps_vis, bl_max_condition, c_cfl, dt_max, skin, &
                          cfl_longitudinal, pair_single, stress_corrected, cfl_interacting)
    real(dp), intent(in) :: alpha_vis, beta_vis, eps_vis, bl_max_condition, c_cfl, dt_max, skin
    integer(i4), intent(in) :: cfl_longitudinal, pair_single, stress_corrected, cfl_interacting
    call sph_set_parameters(alpha_vis, beta_vis, eps_vis, bl_max_condition, pair_single /= 0, &
                            stress_corrected /= 0)
    call integrator_set_parameters(c_cfl, dt_max, skin, cfl_longitudinal /= 0, cfl_interacting /= 0)
  end subroutine set_numerics

  subroutine eos(n, rho, u, mat, p, cs)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: rho(n), u(n)
    integer(i4), intent(in) :: mat(n)
    real(dp), intent(out) :: p(n), cs(n)
    integer(i4) :: i
    !$omp parallel do default(none) shared(n, mat, rho, u, p, cs) schedule(static)
    do i = 1, n
      call eos_evaluate(mat(i), rho(i), u(i), p(i), cs(i))
    end do
    !$omp end parallel do
  end subroutine eos

  !> The EoS of a material given by its parameters (those of set_material), not by a table slot:
  !> it reads and writes no module state, so it may run between or beside a run's calls.
  subroutine eos_parameters(n, rho, u, rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                            shear_modulus, rho_min_cold, cs_min_fraction, p, cs)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: rho(n), u(n)
    real(dp), intent(in) :: rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta
    real(dp), intent(in) :: shear_modulus, rho_min_cold, cs_min_fraction
    real(dp), intent(out) :: p(n), cs(n)
    type(tillotson_material) :: mat
    integer(i4) :: i
    mat = tillotson_parameters(rho0, a, b, bulk_a, bulk_b, e0, e_iv, e_cv, alpha, beta, &
                               shear_modulus, rho_min_cold, cs_min_fraction)
    !$omp parallel do default(none) shared(n, mat, rho, u, p, cs) schedule(static)
    do i = 1, n
      call tillotson_evaluate(mat, rho(i), u(i), p(i), cs(i))
    end do
    !$omp end parallel do
  end subroutine eos_parameters

  !> The damage-relieved pressure of Eq. (12), p_d = (1 - D) p where p < 0, D = dmg3^3.
  subroutine relieved_pressure(n, p, dmg3, p_d)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: p(n), dmg3(n)
    real(dp), intent(out) :: p_d(n)
    p_d = damage_relieved_pressure(p, dmg3)
  end subroutine relieved_pressure

  !> Derivatives of the current state (updates the neighbour lists if needed).
  !> Damage: dmg3 = D^(1/3), its rate ddmg3; flaws of particle i: flaw_eps(flaw_start(i) :
  !> flaw_start(i+1) - 1) (1-based offsets, ascending activation strains).
  !> stats: (1) particles on the Bonet-Lok fallback, (2) kernel-support pairs, (3) 1 if rebuilt.
  !> ierr: a code of module errors (0: none; otherwise the derivatives were not computed).
  subroutine derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, p, &
                         p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, stats, ierr)
    integer(i4), intent(in) :: n, nflaw
    real(dp), intent(inout) :: x(3, n), v(3, n), m(n), rho(n), u(n), s(6, n), dmg3(n)
    integer(i4), intent(inout) :: mat(n), flaw_start(n + 1)
    real(dp), intent(inout) :: flaw_eps(nflaw)
    real(dp), intent(in) :: h
    real(dp), intent(inout) :: p(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), ddmg3(n)
    real(dp), intent(inout) :: p_intact(n), damage_bound(n)
    integer(i8), intent(out) :: stats(3)
    integer(i4), intent(out) :: ierr
    integer(i4) :: n_fallback
    logical :: rebuilt
    call integrator_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, &
                                p, p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, &
                                n_fallback, stats(2), rebuilt, ierr)
    stats(1) = n_fallback
    stats(3) = merge(1_i8, 0_i8, rebuilt)
  end subroutine derivatives

  !> Advances at most max_steps steps or until t = t_stop.
  !> grav, pot: gravity (m s^-2, J/kg) of the last evaluation, gravity_age steps and
  !> gravity_elapsed seconds ago, and its rate of change grav_rate (m s^-3); computed at the
  !> current positions first if have_gravity = 0 (set to 1 on return). stats: (1) steps done, (2) neighbour rebuilds, (3) Bonet-Lok fallbacks
  !> and (4) kernel pairs in the last step, (5) gravity evaluations. dt_last: the last dt (s).
  !> ierr: a code of module errors (0: none; otherwise the step in progress stopped half-way and
  !> the state is not to be continued).
  subroutine advance(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, p, &
                     p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, grav, pot, grav_rate, &
                     have_gravity, gravity_age, gravity_elapsed, t, t_stop, max_steps, &
                     dt_last, stats, ierr)
    integer(i4), intent(in) :: n, max_steps, nflaw
    real(dp), intent(inout) :: x(3, n), v(3, n), m(n), rho(n), u(n), s(6, n), dmg3(n)
    integer(i4), intent(inout) :: mat(n), flaw_start(n + 1)
    real(dp), intent(inout) :: flaw_eps(nflaw)
    real(dp), intent(in) :: h, t_stop
    real(dp), intent(inout) :: p(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), ddmg3(n)
    real(dp), intent(inout) :: p_intact(n), damage_bound(n)
    real(dp), intent(inout) :: grav(3, n), pot(n), grav_rate(3, n)
    integer(i4), intent(inout) :: have_gravity, gravity_age
    real(dp), intent(inout) :: gravity_elapsed, t
    real(dp), intent(out) :: dt_last
    integer(i8), intent(out) :: stats(5)
    integer(i4), intent(out) :: ierr
    integer(i4) :: steps_done, n_rebuilds, n_fallback, n_gravity
    stats = 0
    dt_last = 0.0_dp
    if (have_gravity == 0 .and. integrator_gravity_on()) then
      call integrator_gravity(n, x, m, h, grav, pot, ierr)
      if (ierr /= err_none) return
      have_gravity = 1
      gravity_age = 0
      gravity_elapsed = 0.0_dp
      grav_rate = 0.0_dp
    end if
    call integrator_advance(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, &
                            p, p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, grav, pot, &
                            grav_rate, gravity_age, &
                            gravity_elapsed, t, t_stop, max_steps, &
                            steps_done, dt_last, n_rebuilds, n_fallback, stats(4), n_gravity, ierr)
    stats(1) = steps_done
    stats(2) = n_rebuilds
    stats(3) = n_fallback
    stats(5) = n_gravity
  end subroutine advance

  !> enabled: 1 to include self-gravity in advance; theta: opening angle; leaf: leaf/group size;
  !> every: SPH steps per gravity evaluation (0 = accuracy control with eta and max_every).
  subroutine set_gravity(enabled, theta, leaf, every, max_every, eta)
    integer(i4), intent(in) :: enabled, leaf, every, max_every
    real(dp), intent(in) :: theta, eta
    call gravity_set_parameters(theta, leaf)
    call integrator_set_gravity(enabled /= 0, every, max_every, eta)
  end subroutine set_gravity

  !> Gravitational accelerations (m s^-2) and potentials (J/kg) by the tree (method 1) or by
  !> direct summation (method 0). stats: tree nodes, leaves, particle-particle and
  !> particle-node interactions; seconds: tree build and walk (tree only). ierr: a code of
  !> module errors (0: none).
  subroutine gravity(n, x, m, h, method, acc, pot, stats, seconds, ierr)
    integer(i4), intent(in) :: n, method
    real(dp), intent(in) :: x(3, n), m(n), h
    real(dp), intent(out) :: acc(3, n), pot(n)
    integer(i8), intent(out) :: stats(4)
    real(dp), intent(out) :: seconds(2)
    integer(i4), intent(out) :: ierr
    ierr = err_none
    if (method == 0) then
      call gravity_direct(n, x, m, h, acc, pot)
      stats = 0
      seconds = 0.0_dp
    else
      call gravity_tree_accelerations(n, x, m, h, acc, pot, ierr)
      stats = gravity_tree_stats
      seconds = gravity_tree_seconds
    end if
  end subroutine gravity

  !> The exact softening functions f(q)/q^3 and P(q) of the gravity module at q = r / h.
  !> (for the kernel set by set_kernel_support)
  subroutine gravity_softening_values(n, q, fq3, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: q(n)
    real(dp), intent(out) :: fq3(n), pot(n)
    real(dp) :: qs, e, c
    call kernel_constants(qs, e, c)
    call gravity_softening(q, qs, e, c, fq3, pot)
  end subroutine gravity_softening_values

  !> The Bonet-Lok corrected velocity gradient gradv(a, b, i) = dv^a/dx^b (s^-1), for tests.
  !> ierr: a code of module errors (0: none; otherwise gradv is not computed).
  subroutine velocity_gradient(n, x, v, m, rho, u, s, mat, h, gradv, n_fallback, ierr)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), v(3, n), m(n), rho(n), u(n), s(6, n), h
    integer(i4), intent(in) :: mat(n)
    real(dp), intent(out) :: gradv(3, 3, n)
    integer(i4), intent(out) :: n_fallback, ierr
    real(dp), allocatable :: p(:), p_intact(:), cs(:), acc(:, :), drho(:), du(:), ds(:, :), dmg3(:)
    integer(i8) :: n_pairs
    logical :: rebuilt
    allocate(p(n), p_intact(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), dmg3(n))
    dmg3 = 0.0_dp
    n_fallback = 0
    ! any skin gives the same gradient (lists are exact within the support); 0 builds the tightest
    call nbr_update(n, x, kernel_support() * h, 0.0_dp, rebuilt, ierr)
    if (ierr /= err_none) return
    call sph_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, p, p_intact, cs, acc, drho, du, ds, &
                         n_fallback, n_pairs, ierr, gradv)
  end subroutine velocity_gradient

  !> Fixed particles (is_fixed /= 0 keeps the velocity; n = 0: none) and a uniform external
  !> acceleration g_ext (m s^-2) on the others.
  subroutine set_boundary(n, is_fixed, g_ext)
    integer(i4), intent(in) :: n
    integer(i4), intent(in) :: is_fixed(n)
    real(dp), intent(in) :: g_ext(3)
    call integrator_set_boundary(n, is_fixed, g_ext)
  end subroutine set_boundary

  !> The yield return of module plasticity on given arrays (for tests): s is scaled in place;
  !> y returns the yield strength (Pa) of each particle.
  subroutine apply_yield(n, s, p_intact, p_damaged, dmg3, mat, y, n_yielded)
    integer(i4), intent(in) :: n
    real(dp), intent(inout) :: s(6, n)
    real(dp), intent(in) :: p_intact(n), p_damaged(n), dmg3(n)
    integer(i4), intent(in) :: mat(n)
    real(dp), intent(out) :: y(n)
    integer(i4), intent(out) :: n_yielded
    integer(i4) :: i
    do i = 1, n
      y(i) = yield_strength(mat(i), p_intact(i), p_damaged(i), dmg3(i)**3)
    end do
    call yield_return(n, s, p_intact, p_damaged, dmg3, mat, n_yielded)
  end subroutine apply_yield

  !> Yield and friction parameters of material imat (module plasticity): cohesion y0 (Pa),
  !> intact friction mu_i, limit y_m (Pa, <= 0: no yield), damaged friction mu_d.
  subroutine set_strength(imat, y0, mu_i, y_m, mu_d)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: y0, mu_i, y_m, mu_d
    call plasticity_set_material(imat, y0, mu_i, y_m, mu_d)
  end subroutine set_strength

  !> Crack growth speed of material imat in units of its P-wave speed, and R_s / h (module damage).
  subroutine set_fracture(imat, speed_fraction, size_factor, count_exponent)
    integer(i4), intent(in) :: imat
    real(dp), intent(in) :: speed_fraction, size_factor, count_exponent
    call damage_set_material(imat, speed_fraction)
    call damage_set_parameters(size_factor, count_exponent)
  end subroutine set_fracture

  !> Builds lists of all pairs closer than r_list (m); returns the number of list entries and ierr
  !> (a code of module errors; 0: none, otherwise no lists and total = 0).
  subroutine build_neighbours(n, x, r_list, total, ierr)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), r_list
    integer(i8), intent(out) :: total
    integer(i4), intent(out) :: ierr
    call nbr_build(n, x, r_list, ierr)
    total = nbr_total
  end subroutine build_neighbours

  !> The most list entries a build may hold (limit <= 0: the default, 2**31 - 2): tests lower it
  !> to reach the error path of a build with too many pairs.
  subroutine set_neighbour_entry_limit(limit)
    integer(i8), intent(in) :: limit
    call nbr_set_entry_limit(limit)
  end subroutine set_neighbour_entry_limit

  !> Copies out the lists of the last build in particle order: start (n + 1, 1-based offsets,
  !> the list of particle i at start(i):start(i+1)-1) and list (total, particle indices).
  subroutine get_neighbours(n, total, start, list)
    integer(i4), intent(in) :: n
    integer(i8), intent(in) :: total
    integer(i4), intent(out) :: start(n + 1), list(total)
    integer(i4) :: i, ip, k, next
    if (total /= nbr_total .or. n + 1 /= size(nbr_start)) then
      start = -1          ! not the last build: refuse rather than return stale memory
      list = -1
      return
    end if
    next = 1
    do i = 1, n
      start(i) = next
      ip = nbr_rank(i)
      do k = nbr_start(ip), nbr_start(ip + 1) - 1
        list(next) = nbr_order(nbr_list(k))
        next = next + 1
      end do
    end do
    start(n + 1) = next
  end subroutine get_neighbours

  subroutine invalidate_neighbours()
    call nbr_invalidate()
  end subroutine invalidate_neighbours

  !> Accumulated wall-clock seconds per phase (module timers): neighbours, SPH set-up, SPH
  !> pairs, damage, plasticity, integration, gravity build, gravity walk (names: phase_name).
  !> n: the number of slots wanted (kernel_layout's n_timer_slots); slots beyond n_timers are 0.
  subroutine get_phase_seconds(n, seconds)
    integer(i4), intent(in) :: n
    real(dp), intent(out) :: seconds(n)
    integer(i4) :: k
    k = min(n, n_timers)
    seconds = 0.0_dp
    seconds(1:k) = timer_seconds(1:k)
  end subroutine get_phase_seconds

  subroutine clear_phase_seconds()
    call timer_reset()
  end subroutine clear_phase_seconds

  !> nsteps steps of the damped periodic relaxation of module relaxation (initial conditions).
  !> ierr: a code of module errors (0: none).
  subroutine relax_periodic_steps(n, x, v, m, h, box, c, dt, damping, skin, nsteps, rho, rel_std, &
                                  ierr)
    integer(i4), intent(in) :: n, nsteps
    real(dp), intent(inout) :: x(3, n), v(3, n)
    real(dp), intent(in) :: m(n), h, box, c, dt, damping, skin
    real(dp), intent(inout) :: rho(n)
    real(dp), intent(out) :: rel_std
    integer(i4), intent(out) :: ierr
    call relax_periodic(n, x, v, m, h, box, c, dt, damping, skin, nsteps, rho, rel_std, ierr)
  end subroutine relax_periodic_steps

  !> Intrinsic collision probabilities (m^-2 s^-1), collision-weighted mean impact speeds (m/s)
  !> of the pairs (k1, k2) (1-based) of the orbits (a m, e, inc rad), and their summed
  !> collision-weighted speed histogram on [0, u_max) in n_bins bins plus the part above
  !> (module impact_speeds). ierr: 0; 1 GSL failed; 2 bad arguments.
  subroutine impact_pair_speeds(n, a, e, inc, n_pairs, k1, k2, gm, n_nodes, n_bins, u_max, &
                                p_i, u_mean, hist, ierr)
    integer(i4), intent(in) :: n, n_pairs, n_nodes, n_bins
    real(dp), intent(in) :: a(n), e(n), inc(n), gm, u_max
    integer(i4), intent(in) :: k1(n_pairs), k2(n_pairs)
    real(dp), intent(out) :: p_i(n_pairs), u_mean(n_pairs), hist(n_bins + 1)
    integer(i4), intent(out) :: ierr
    call pair_speeds(n, a, e, inc, n_pairs, k1, k2, gm, n_nodes, n_bins, u_max, p_i, u_mean, &
                     hist, ierr)
  end subroutine impact_pair_speeds

end module api
