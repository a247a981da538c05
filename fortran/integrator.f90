!> Time integration: the predictor-corrector leapfrog of Sugiura et al. 2018, Appendix A.
!>   x^{n+1} = x^n + v^n dt + (dv/dt)^n dt^2 / 2                          (A.1)
!>   q*      = q^n + (dq/dt)^n dt              for q = v, rho, u, S        (A.2)
!>   (dq/dt)^{n+1} from (x^{n+1}, q*)          (one derivative evaluation per step)
!>   q^{n+1} = q^n + ((dq/dt)^n + (dq/dt)^{n+1}) dt / 2                   (A.1)
!> implemented as q^{n+1} = q* + ((dq/dt)^{n+1} - (dq/dt)^n) dt / 2, which is the same update and
!> needs only the previous derivatives kept, not the previous state. The derivatives of step n+1
!> are those of the next step's predictor.
!>
!> Self-gravity (the sum of g_ij in Eq. 2) is part of dv/dt in the predictor-corrector, as in the
!> paper, but the tree is evaluated only every k steps (gravity_every > 0), at the new positions
!> x^{n+1} of the step where it is due; in between, g is extrapolated linearly in time from the
!> last two evaluations, g(t) = g_last + (t - t_last) (g_last - g_prev) / (t_last - t_prev), so
!> the step uses dv/dt = a_SPH + g(t) and the force carries no lag of half an interval (holding g
!> constant did: over half a Kepler orbit it tripled the separation error at k ~ 9).
!> k = 1 is exactly the paper's scheme (the extrapolation interval is then zero). With gravity_every = 0, k is set
!> by the accuracy control
!>     k dt <= eta_grav sqrt(h / max_i |g_i|),   1 <= k <= gravity_max_every,
!> the kick interval being a small fraction of the free-fall time over one smoothing length (the
!> usual acceleration criterion of N-body codes). The number of steps since the last evaluation
!> (gravity_age), the time since it (gravity_elapsed) and the rate dg/dt (grav_rate) are part of the
!> state, so that chunked runs and restarts take the same steps.
!> (An impulse "kick - k steps - kick" scheme was tried first: its predicted velocities lack the
!> pending gravity kick, which is of the order of the internal flow in a self-gravitating body,
!> and the energy error grew accordingly.)
!> Boundary particles and external field (for verification problems such as a bar pulled at its
!> ends or a block on a slope): particles marked fixed keep their velocity (their dv/dt is zero;
!> they still carry stress, damage and density), and a uniform external acceleration g_ext
!> (m s^-2, default 0) acts on all other particles.
!> Time step, Eq. (A.3): dt = C_CFL min_i h / c_i with C_CFL a runtime parameter (0.55 by default,
!> pyexp.sph.Numerics), capped by dt_max when dt_max > 0 and never past t_stop. The signal speed
!> c_i is a runtime choice:
!>   cfl_longitudinal = .true. (default): c_i = sqrt(c_s,i^2 + 4/3 mu_i / rho_i), the P-wave speed of
!>       the elastic solid (4.6 km/s for basalt), its fastest signal;
!>   cfl_longitudinal = .false.: c_i = c_s,i, the bulk sound speed, as Eq. (A.3) is written.
!> Which particles enter the minimum is a runtime choice too (Numerics.cfl_particles):
!>   cfl_interacting_only = .false. (default): all of them, as Eq. (A.3) is written;
!>   cfl_interacting_only = .true.: only those with another particle within r_support now
!>       (found in its Verlet list, which the step first makes valid at the current positions:
!>       so the choice depends on the positions alone, not on when the lists were built, and a
!>       restart takes the same steps). A particle without one has no pair term acting on it or
!>       through it: it moves under gravity alone and its density, energy and stress are
!>       frozen, so its signal speed limits nothing. Such a
!>       fragment of one particle keeps the density it had when it flew off (the continuity
!>       equation), and since c_i grows as rho_i^(-1/2), one escaped particle at rho = 45 kg/m^3
!>       set the step of a 1e5-particle collision to 0.09 s, where its remnant allowed 0.24 s.
!>       What is not covered: a particle that comes within r_support of another during the step
!>       whose dt left it out; its first pair terms are at the kernel's edge (W(3h) / W(0) =
!>       e^-9), and from the next step on it is counted. If no particle has a neighbour (or the
!>       lists are not built), all particles are counted.
!> Why: this scheme takes each step's derivatives at the predicted state (one evaluation per
!> step), and for the velocity and stress of a solid, coupled through the integrated S and rho,
!> that amplifies an undamped oscillation of frequency omega by |lambda|^2 = 1 + (omega dt)^4 / 2
!> per step; the artificial viscosity damps it, up to a Courant number near 0.7 measured with
!> the P-wave speed (breathing basalt sphere, pyexp.verification.cfl_stability_study). The
!> paper's C_CFL = 0.5 with the bulk speed is 0.73 with the P-wave speed: there the energy grows
!> without bound (9 times the oscillation's kinetic energy in 12 periods at 2000 particles).
module integrator
  use kinds, only: dp, i4, i8
  use errors, only: err_none, err_allocation
  use timers, only: timer_now, timer_add, t_neighbours, t_damage, t_plasticity, t_integration
  use kernel, only: kernel_support
  use neighbours, only: nbr_update, nbr_start, nbr_list, nbr_order, nbr_rank
  use sph_solid, only: sph_derivatives, sph_pressures
  use eos_tillotson, only: eos_shear_modulus
  use gravity_tree, only: gravity_tree_accelerations
  use damage, only: damage_rates, damage_limit
  use plasticity, only: yield_return
  implicit none
  private
  public :: integrator_set_parameters, integrator_set_gravity, integrator_set_boundary, &
            integrator_gravity_on, integrator_derivatives, &
            integrator_advance, integrator_time_step, integrator_gravity

  real(dp), save :: c_cfl = 0.55_dp
  real(dp), save :: dt_max = 0.0_dp
  real(dp), save :: skin_factor = 0.25_dp       ! Verlet skin in units of h
  logical, save :: cfl_longitudinal = .true.
  logical, save :: cfl_interacting_only = .false.   ! Numerics.cfl_particles == "interacting"
  logical, save :: gravity_on = .false.
  real(dp), save :: external_acceleration(3) = 0.0_dp
  logical, allocatable, save :: fixed(:)      ! empty: no fixed particles
  integer(i4), save :: gravity_every = 0        ! k; 0 = set by the accuracy control
  integer(i4), save :: gravity_max_every = 100
  real(dp), save :: gravity_eta = 0.1_dp

  real(dp), allocatable, save :: old_acc(:, :), old_drho(:), old_du(:), old_ds(:, :)
  real(dp), allocatable, save :: old_ddmg3(:), dmg3_start(:)

contains

  subroutine integrator_set_parameters(cfl, max_dt, skin, longitudinal, interacting_only)
    real(dp), intent(in) :: cfl, max_dt, skin
    logical, intent(in) :: longitudinal, interacting_only
    c_cfl = cfl
    cfl_longitudinal = longitudinal
    cfl_interacting_only = interacting_only
    dt_max = max_dt
    skin_factor = skin
  end subroutine integrator_set_parameters

  subroutine integrator_set_gravity(enabled, every, max_every, eta)
    logical, intent(in) :: enabled
    integer(i4), intent(in) :: every, max_every
    real(dp), intent(in) :: eta
    gravity_on = enabled
    gravity_every = every
    gravity_max_every = max(1, max_every)
    gravity_eta = eta
  end subroutine integrator_set_gravity

  logical function integrator_gravity_on()
    integrator_gravity_on = gravity_on
  end function integrator_gravity_on

  !> is_fixed(i) /= 0 holds particle i's velocity; n = 0 clears the mask. g_ext: uniform external
  !> acceleration (m s^-2) on the other particles.
  subroutine integrator_set_boundary(n, is_fixed, g_ext)
    integer(i4), intent(in) :: n
    integer(i4), intent(in) :: is_fixed(n)
    real(dp), intent(in) :: g_ext(3)
    if (allocated(fixed)) deallocate(fixed)
    if (n > 0) then
      if (any(is_fixed /= 0)) then
        allocate(fixed(n))
        fixed = is_fixed /= 0
      end if
    end if
    external_acceleration = g_ext
  end subroutine integrator_set_boundary

  !> Total dv/dt of particle i: SPH, self-gravity (extrapolated by elapsed s), external field;
  !> zero for fixed particles.
  pure function total_acceleration(i, acc_i, grav_i, rate_i, elapsed) result(a)
    integer(i4), intent(in) :: i
    real(dp), intent(in) :: acc_i(3), grav_i(3), rate_i(3), elapsed
    real(dp) :: a(3)
    a = acc_i + external_acceleration
    if (gravity_on) a = a + grav_i + rate_i * elapsed     ! Eq. (2): the sum of g_ij (extrapolated)
    if (allocated(fixed)) then
      if (fixed(i)) a = 0.0_dp
    end if
  end function total_acceleration

  !> Tree gravity at the current positions; ierr: a code of module errors.
  subroutine integrator_gravity(n, x, m, h, grav, pot, ierr)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), m(n), h
    real(dp), intent(out) :: grav(3, n), pot(n)
    integer(i4), intent(out) :: ierr
    call gravity_tree_accelerations(n, x, m, h, grav, pot, ierr)   ! timed by the gravity module
  end subroutine integrator_gravity

  !> Steps between gravity evaluations: gravity_every, or the accuracy control for steps of dt.
  integer(i4) function interval(n, grav, h, dt) result(k)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: grav(3, n), h, dt
    real(dp) :: g2max, tau
    integer(i4) :: i
    if (gravity_every > 0) then
      k = gravity_every
      return
    end if
    g2max = 0.0_dp
    !$omp parallel do default(none) shared(n, grav) reduction(max:g2max) schedule(static)
    do i = 1, n
      g2max = max(g2max, sum(grav(:, i)**2))
    end do
    !$omp end parallel do
    if (g2max <= 0.0_dp) then
      k = gravity_max_every
    else
      tau = gravity_eta * sqrt(h / sqrt(g2max))
      k = int(max(1.0_dp, min(real(gravity_max_every, dp), tau / dt)), i4)
    end if
  end function interval

  !> x: positions, used with cfl_interacting_only (the lists must be valid at them).
  real(dp) function integrator_time_step(n, x, cs, rho, mat, h, t, t_stop) result(dt)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), cs(n), rho(n), h, t, t_stop
    integer(i4), intent(in) :: mat(n)
    real(dp) :: c2max
    integer(i4) :: i
    dt = 0.0_dp
    if (cfl_interacting_only) then
      if (lists_cover(n)) dt = interacting_time_step(n, x, cs, rho, mat, h)
    end if
    if (.not. (dt > 0.0_dp)) then   ! all particles (also when none has a neighbour)
      ! this block is the rule of the paper as it was before cfl_particles existed, written
      ! the same way so that the compiler forms c2 the same way (bit-for-bit the same steps)
      if (cfl_longitudinal) then
        c2max = 0.0_dp
        !$omp parallel do default(none) shared(n, cs, rho, mat) reduction(max:c2max) schedule(static)
        do i = 1, n
          c2max = max(c2max, cs(i) * cs(i) + 4.0_dp / 3.0_dp * eos_shear_modulus(mat(i)) / rho(i))
        end do
        !$omp end parallel do
        dt = c_cfl * h / sqrt(c2max)                  ! Eq. (A.3), P-wave speed
      else
        dt = c_cfl * h / maxval(cs)                   ! Eq. (A.3) as written
      end if
    end if
    if (dt_max > 0.0_dp) dt = min(dt, dt_max)
    if (t + dt > t_stop) dt = t_stop - t
  end function integrator_time_step

  !> The lists are built for these n particles (and hold at least one entry).
  logical function lists_cover(n)
    integer(i4), intent(in) :: n
    lists_cover = .false.
    if (.not. (allocated(nbr_start) .and. allocated(nbr_rank))) return
    if (size(nbr_start) /= n + 1 .or. size(nbr_rank) /= n) return
    lists_cover = nbr_start(n + 1) > 1
  end function lists_cover

  !> Eq. (A.3) over the particles with another particle closer than r_support (c_i as chosen by
  !> cfl_longitudinal); 0 when there is none.
  real(dp) function interacting_time_step(n, x, cs, rho, mat, h) result(dt)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), cs(n), rho(n), h
    integer(i4), intent(in) :: mat(n)
    real(dp) :: c2, c2max, r2_support
    integer(i4) :: i
    c2max = 0.0_dp
    r2_support = (kernel_support() * h)**2
    !$omp parallel do default(none) shared(n, x, cs, rho, mat, r2_support, cfl_longitudinal) &
    !$omp   private(c2) reduction(max:c2max) schedule(static)
    do i = 1, n
      c2 = cs(i) * cs(i)
      if (cfl_longitudinal) c2 = c2 + 4.0_dp / 3.0_dp * eos_shear_modulus(mat(i)) / rho(i)
      ! c2max here is this thread's running maximum: only a particle that would raise it needs
      ! the neighbour search (a few per thread), and the maximum comes out the same
      if (c2 > c2max) then
        if (has_neighbour(n, x, i, r2_support)) c2max = c2
      end if
    end do
    !$omp end parallel do
    dt = 0.0_dp
    if (c2max > 0.0_dp) dt = c_cfl * h / sqrt(c2max)
  end function interacting_time_step

  !> Another particle lies closer to particle i than sqrt(r2) (searched in i's Verlet list,
  !> valid at x; a particle inside a body finds one among its first entries).
  logical function has_neighbour(n, x, i, r2)
    integer(i4), intent(in) :: n, i
    real(dp), intent(in) :: x(3, n), r2
    integer(i4) :: p, jj, j
    has_neighbour = .true.
    p = nbr_rank(i)
    do jj = nbr_start(p), nbr_start(p + 1) - 1
      j = nbr_order(nbr_list(jj))
      if (sum((x(:, j) - x(:, i))**2) < r2) return
    end do
    has_neighbour = .false.
  end function has_neighbour

  !> Neighbour update plus derivatives at the current state, including d(D^(1/3))/dt (ddmg3)
  !> and the damage bound of the active flaws (module damage).
  !> p_intact (the EoS pressure before Eq. 12) and damage_bound are kept in the state: the next
  !> step's predictor uses them, so a restart needs them.
  !> ierr: err_none, or the neighbour search's error code (module errors); the derivatives are
  !> then not computed.
  subroutine integrator_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, &
                                    flaw_eps, p, p_intact, damage_bound, cs, acc, drho, du, ds, &
                                    ddmg3, n_fallback, n_pairs, rebuilt, ierr)
    integer(i4), intent(in) :: n, nflaw
    real(dp), intent(in) :: x(3, n), v(3, n), m(n), rho(n), u(n), s(6, n), h, dmg3(n)
    integer(i4), intent(in) :: mat(n), flaw_start(n + 1)
    real(dp), intent(in) :: flaw_eps(nflaw)
    real(dp), intent(out) :: p(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), ddmg3(n)
    real(dp), intent(out) :: p_intact(n), damage_bound(n)
    integer(i4), intent(out) :: n_fallback
    integer(i8), intent(out) :: n_pairs
    logical, intent(out) :: rebuilt
    integer(i4), intent(out) :: ierr
    real(dp) :: t0

    n_fallback = 0
    n_pairs = 0
    rebuilt = .false.
    call ensure_work_arrays(n, ierr)
    if (ierr /= err_none) return
    t0 = timer_now()
    call nbr_update(n, x, kernel_support() * h, skin_factor * h, rebuilt, ierr)
    call timer_add(t_neighbours, t0)
    if (ierr /= err_none) return
    call sph_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, p, p_intact, cs, acc, drho, du, ds, &
                         n_fallback, n_pairs, ierr)           ! timed by module sph_solid
    if (ierr /= err_none) return
    t0 = timer_now()
    call damage_rates(n, s, p_intact, mat, h, dmg3, flaw_start, nflaw, flaw_eps, ddmg3, damage_bound)
    call timer_add(t_damage, t0)
  end subroutine integrator_derivatives

  !> Advances at most max_steps steps, stopping when t reaches t_stop. On entry acc, drho, du, ds,
  !> p and cs hold the derivatives of the current state and, with gravity on, grav and pot the
  !> gravity of the last evaluation, gravity_age steps ago; on exit the same for the final state.
  !> ierr /= err_none (module errors): the step in progress stopped half-way (after its
  !> predictor), so the state is not to be continued; steps_done counts the completed steps.
  subroutine integrator_advance(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, &
                                p, p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, grav, pot, &
                                grav_rate, gravity_age, gravity_elapsed, t, t_stop, max_steps, steps_done, dt_last, n_rebuilds, &
                                n_fallback, n_pairs, n_gravity, ierr)
    integer(i4), intent(in) :: n, max_steps, nflaw
    real(dp), intent(inout) :: x(3, n), v(3, n), rho(n), u(n), s(6, n), dmg3(n)
    real(dp), intent(in) :: m(n), h, t_stop, flaw_eps(nflaw)
    integer(i4), intent(in) :: mat(n), flaw_start(n + 1)
    real(dp), intent(inout) :: p(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), ddmg3(n), t
    real(dp), intent(inout) :: p_intact(n), damage_bound(n)
    real(dp), intent(inout) :: grav(3, n), pot(n), grav_rate(3, n), gravity_elapsed
    integer(i4), intent(inout) :: gravity_age
    integer(i4), intent(out) :: steps_done, n_rebuilds, n_fallback, n_gravity
    integer(i8), intent(out) :: n_pairs
    real(dp), intent(out) :: dt_last
    integer(i4), intent(out) :: ierr
    real(dp) :: dt
    integer(i4) :: step
    logical :: rebuilt, evaluate_gravity, last

    steps_done = 0
    n_rebuilds = 0
    n_fallback = 0
    n_pairs = 0
    n_gravity = 0
    dt_last = 0.0_dp
    call ensure_work_arrays(n, ierr)
    if (ierr /= err_none) return
    do step = 1, max_steps
      if (t >= t_stop) exit
      if (cfl_interacting_only) then      ! lists valid here, whatever ran since the last step
        call nbr_update(n, x, kernel_support() * h, skin_factor * h, rebuilt, ierr)
        if (ierr /= err_none) exit
        if (rebuilt) n_rebuilds = n_rebuilds + 1
      end if
      dt = integrator_time_step(n, x, cs, rho, mat, h, t, huge(1.0_dp))
      if (.not. (dt > 0.0_dp)) exit
      last = t + dt >= t_stop
      if (last) dt = t_stop - t
      evaluate_gravity = .false.
      if (gravity_on) evaluate_gravity = gravity_age + 1 >= interval(n, grav, h, dt)
      call sph_step(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, p, p_intact, &
                    damage_bound, cs, acc, drho, du, ds, ddmg3, grav, pot, grav_rate, &
                    gravity_elapsed, dt, &
                    evaluate_gravity, n_fallback, n_pairs, rebuilt, ierr)
      if (ierr /= err_none) exit
      if (rebuilt) n_rebuilds = n_rebuilds + 1
      if (evaluate_gravity) then
        n_gravity = n_gravity + 1
        gravity_age = 0
        gravity_elapsed = 0.0_dp
      else if (gravity_on) then
        gravity_age = gravity_age + 1
        gravity_elapsed = gravity_elapsed + dt
      end if
      t = t + dt
      if (last) t = t_stop          ! exactly, so that no sliver of a step remains
      steps_done = steps_done + 1
      dt_last = dt
    end do
  end subroutine integrator_advance

  !> One predictor-corrector step of dt (Appendix A); with gravity on, dv/dt = a_SPH + g(t) with
  !> g(t) = grav + grav_rate (t - t_last), t - t_last = elapsed at the start of the step; if
  !> evaluate_gravity the tree gives grav at the new positions before the corrector, and the rate
  !> is updated from the two last evaluations. ierr /= err_none: stopped before the corrector.
  subroutine sph_step(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, p, &
                      p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, grav, pot, grav_rate, &
                      elapsed, dt, evaluate_gravity, n_fallback, n_pairs, rebuilt, ierr)
    integer(i4), intent(in) :: n, nflaw
    real(dp), intent(inout) :: x(3, n), v(3, n), rho(n), u(n), s(6, n), dmg3(n)
    real(dp), intent(in) :: m(n), h, dt, flaw_eps(nflaw)
    integer(i4), intent(in) :: mat(n), flaw_start(n + 1)
    real(dp), intent(inout) :: p(n), cs(n), acc(3, n), drho(n), du(n), ds(6, n), ddmg3(n)
    real(dp), intent(inout) :: p_intact(n), damage_bound(n)
    real(dp), intent(inout) :: grav(3, n), pot(n)
    real(dp), intent(inout) :: grav_rate(3, n)
    real(dp), intent(in) :: elapsed
    logical, intent(in) :: evaluate_gravity
    integer(i4), intent(out) :: n_fallback
    integer(i8), intent(out) :: n_pairs
    logical, intent(out) :: rebuilt
    integer(i4), intent(out) :: ierr
    real(dp) :: half_dt, t0, a(3), elapsed_new
    integer(i4) :: i, n_yielded

    t0 = timer_now()
    ! Eqs. (A.1) (positions) and (A.2) (the predictor q* = q^n + (dq/dt)^n dt)
    !$omp parallel do default(none) schedule(static) private(a) &
    !$omp   shared(n, acc, grav, grav_rate, elapsed, x, v, dt, rho, drho, u, du, s, ds, dmg3, ddmg3, &
    !$omp          old_acc, old_drho, old_du, old_ds, old_ddmg3, dmg3_start)
    do i = 1, n
      a = total_acceleration(i, acc(:, i), grav(:, i), grav_rate(:, i), elapsed)
      x(:, i) = x(:, i) + v(:, i) * dt + 0.5_dp * a * dt * dt           ! Eq. (A.1)
      old_acc(:, i) = a
      old_drho(i) = drho(i)
      old_du(i) = du(i)
      old_ds(:, i) = ds(:, i)
      old_ddmg3(i) = ddmg3(i)
      dmg3_start(i) = dmg3(i)
      v(:, i) = v(:, i) + a * dt                                        ! Eq. (A.2)
      rho(i) = rho(i) + drho(i) * dt
      u(i) = u(i) + du(i) * dt
      s(:, i) = s(:, i) + ds(:, i) * dt
      dmg3(i) = dmg3(i) + ddmg3(i) * dt
    end do
    !$omp end parallel do
    call damage_limit(n, dmg3, dmg3_start, damage_bound)
    ! the predicted stress is returned to the yield surface of the predicted state (its own
    ! pressure, not the last step's) before the derivatives are taken from it
    call sph_pressures(n, rho, u, mat, dmg3, p, p_intact)
    call timer_add(t_integration, t0)
    call yield_return(n, s, p_intact, p, dmg3, mat, n_yielded)
    call timer_add(t_plasticity, t0)

    elapsed_new = elapsed + dt
    if (evaluate_gravity) then
      ! the previous gravity parks in grav_rate while the tree fills grav: no third array
      !$omp parallel do default(none) shared(n, grav_rate, grav) schedule(static)
      do i = 1, n
        grav_rate(:, i) = grav(:, i)
      end do
      !$omp end parallel do
      call integrator_gravity(n, x, m, h, grav, pot, ierr)
      if (ierr /= err_none) return
      !$omp parallel do default(none) shared(n, grav_rate, grav, elapsed_new) schedule(static)
      do i = 1, n
        grav_rate(:, i) = (grav(:, i) - grav_rate(:, i)) / elapsed_new
      end do
      !$omp end parallel do
      elapsed_new = 0.0_dp
    end if
    call integrator_derivatives(n, x, v, m, rho, u, s, mat, h, dmg3, flaw_start, nflaw, flaw_eps, &
                                p, p_intact, damage_bound, cs, acc, drho, du, ds, ddmg3, &
                                n_fallback, n_pairs, rebuilt, ierr)
    if (ierr /= err_none) return

    t0 = timer_now()
    half_dt = 0.5_dp * dt
    ! Eq. (A.1), the corrector, as q^{n+1} = q* + ((dq/dt)^{n+1} - (dq/dt)^n) dt / 2
    !$omp parallel do default(none) schedule(static) private(a) &
    !$omp   shared(n, acc, grav, grav_rate, elapsed_new, half_dt, v, rho, drho, u, du, s, ds, dmg3, &
    !$omp          ddmg3, old_acc, old_drho, old_du, old_ds, old_ddmg3)
    do i = 1, n
      a = total_acceleration(i, acc(:, i), grav(:, i), grav_rate(:, i), elapsed_new)
      v(:, i) = v(:, i) + (a - old_acc(:, i)) * half_dt                 ! Eq. (A.1)
      rho(i) = rho(i) + (drho(i) - old_drho(i)) * half_dt
      u(i) = u(i) + (du(i) - old_du(i)) * half_dt
      s(:, i) = s(:, i) + (ds(:, i) - old_ds(:, i)) * half_dt
      dmg3(i) = dmg3(i) + (ddmg3(i) - old_ddmg3(i)) * half_dt
    end do
    !$omp end parallel do
    ! damage stays monotone and bounded; the deviatoric stress returns to the yield surface
    call damage_limit(n, dmg3, dmg3_start, damage_bound)
    call timer_add(t_integration, t0)
    call yield_return(n, s, p_intact, p, dmg3, mat, n_yielded)
    call timer_add(t_plasticity, t0)
  end subroutine sph_step

  !> The derivatives of the step's start, kept for the corrector; ierr: err_none or
  !> err_allocation (module errors).
  subroutine ensure_work_arrays(n, ierr)
    integer(i4), intent(in) :: n
    integer(i4), intent(out) :: ierr
    integer :: stat
    ierr = err_none
    if (allocated(old_acc)) then
      if (size(old_acc, 2) == n) return
    end if
    ! one by one: after a failed allocation some of them may be allocated and others not
    if (allocated(old_acc)) deallocate(old_acc)
    if (allocated(old_drho)) deallocate(old_drho)
    if (allocated(old_du)) deallocate(old_du)
    if (allocated(old_ds)) deallocate(old_ds)
    if (allocated(old_ddmg3)) deallocate(old_ddmg3)
    if (allocated(dmg3_start)) deallocate(dmg3_start)
    ! old_acc last: it marks the set as allocated
    allocate(old_drho(n), old_du(n), old_ds(6, n), old_ddmg3(n), dmg3_start(n), old_acc(3, n), &
             stat=stat)
    if (stat /= 0) then
      if (allocated(old_acc)) deallocate(old_acc)
      ierr = err_allocation
    end if
  end subroutine ensure_work_arrays

end module integrator
