!> Wall-clock seconds accumulated per phase of the time step, for the benchmark's profile
!> (pyexp bench, docs/performance.md). Timers are read only outside parallel regions, so the
!> cost is a few omp_get_wtime calls per step.
module timers
  use kinds, only: dp, i4
  use omp_lib, only: omp_get_wtime
  implicit none
  private
  public :: timer_add, timer_reset, timer_now, timer_seconds, n_timers, timer_names
  public :: t_neighbours, t_sph_setup, t_sph_pairs, t_damage, t_plasticity, t_integration, &
            t_gravity_build, t_gravity_walk

  integer(i4), parameter :: t_neighbours = 1     ! Verlet test and list builds
  integer(i4), parameter :: t_sph_setup = 2      ! EoS and the gather into the lists' order
  integer(i4), parameter :: t_sph_pairs = 3      ! the pair pass: Eqs. (1)-(3), (6), (8)-(11)
  integer(i4), parameter :: t_damage = 4         ! crack growth rates and the damage bound
  integer(i4), parameter :: t_plasticity = 5     ! the yield return, Eqs. (13)-(14)
  integer(i4), parameter :: t_integration = 6    ! predictor, corrector, time step, pressures
  integer(i4), parameter :: t_gravity_build = 7  ! tree build
  integer(i4), parameter :: t_gravity_walk = 8   ! tree walk
  integer(i4), parameter :: n_timers = 8
  !> the names of the slots above, in slot order: pyexp.sph.PHASES is checked against them
  character(len=16), parameter :: timer_names(n_timers) = [character(len=16) :: &
    "neighbours", "sph_setup", "sph_pairs", "damage", "plasticity", "integration", &
    "gravity_build", "gravity_walk"]

  real(dp), save :: timer_seconds(n_timers) = 0.0_dp

contains

  real(dp) function timer_now()
    timer_now = omp_get_wtime()
  end function timer_now

  !> Adds the time since t0 (from timer_now) to phase slot; returns the current time in t0.
  subroutine timer_add(slot, t0)
    integer(i4), intent(in) :: slot
    real(dp), intent(inout) :: t0
    real(dp) :: t1
    t1 = omp_get_wtime()
    timer_seconds(slot) = timer_seconds(slot) + (t1 - t0)
    t0 = t1
  end subroutine timer_add

  subroutine timer_reset()
    timer_seconds = 0.0_dp
  end subroutine timer_reset

end module timers
