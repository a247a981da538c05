!> Relaxation of a random particle distribution in a periodic cube into a uniform, isotropic one,
!> the initial-condition procedure of Sugiura, Kobayashi & Inutsuka 2018, Sect. 3.1: particles
!> move under forces anti-parallel to density gradients until the standard deviation of the SPH
!> density is below a tolerance (0.1 % of the mean in the paper).
!>
!> The force is that of an isothermal SPH gas, p = c^2 rho, whose pressure gradient points down
!> the density gradient:
!>     a_i = -c^2 sum_j m_j (1 / rho_i + 1 / rho_j) grad_i W_ij,
!>     rho_i = sum_j m_j W_ij (self included),
!> with the project's kernel (module kernel) and a velocity damped by a factor (1 - damping) per
!> step, so the gas comes to rest where the forces balance. Damped dynamics rather than pure
!> gradient descent because long-wavelength density modes then decay in a sound crossing time
!> (~ box / (c dt) steps) instead of a diffusion time (~ (box / h)^2 steps).
!>
!> Periodicity: the neighbour lists of module neighbours are built over the particles plus ghost
!> images of those within the list radius of a face (shifted by +-box along each axis). Ghost
!> positions follow their originals every step; the lists and the ghost set are rebuilt when a
!> particle has moved more than skin / 2 since the last build (the same validity argument as for
!> the lists themselves: any image pair closer than the support now was closer than the list
!> radius at the build, when the original was inside the box).
module relaxation
  use kinds, only: dp, i4, i8
  use errors, only: err_none
  use kernel, only: kernel_support, kernel_w, kernel_grad_factor
  use neighbours, only: nbr_build, nbr_invalidate, nbr_start, nbr_list, nbr_order, nbr_rank
  implicit none
  private
  public :: relax_periodic

  real(dp), allocatable, save :: x_at_build(:, :)
  integer(i4), allocatable, save :: ghost_of(:)           ! original of each ghost
  real(dp), allocatable, save :: ghost_shift(:, :)        ! its shift (m)

contains

  !> Advances the damped periodic gas nsteps steps of dt (s) with sound speed c (m/s).
  !> x (3, n) in [0, box)^3 (m) is wrapped into the box at each rebuild; v (3, n) (m/s) persists
  !> between calls. Returns each particle's density after the last step and the relative standard
  !> deviation of the densities. Each call starts with a fresh build and ends by invalidating the
  !> lists, so relaxation and the SPH integrator never see each other's lists.
  !> ierr: err_none, or the neighbour search's error code (module errors), rho and rel_std then
  !> undefined.
  subroutine relax_periodic(n, x, v, m, h, box, c, dt, damping, skin, nsteps, rho, rel_std, ierr)
    integer(i4), intent(in) :: n, nsteps
    real(dp), intent(inout) :: x(3, n), v(3, n)
    real(dp), intent(in) :: m(n), h, box, c, dt, damping, skin
    real(dp), intent(out) :: rho(n), rel_std
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: xa(:, :), rho_all(:), acc(:, :)
    real(dp) :: r_support, d(3), r2, g, w0, mean, max_d2, c2, keep
    integer(i4) :: step, i, ip, jj, j, n_all, ng

    r_support = kernel_support() * h
    w0 = kernel_w(0.0_dp, h)
    c2 = c * c
    keep = 1.0_dp - damping
    allocate(acc(3, n))
    rel_std = huge(1.0_dp)
    call rebuild()
    if (ierr /= err_none) return
    ng = size(ghost_of)
    n_all = n + ng
    allocate(xa(3, n_all), rho_all(n_all))

    do step = 1, nsteps
      max_d2 = 0.0_dp
      !$omp parallel do default(none) shared(n, x, x_at_build) reduction(max:max_d2) schedule(static)
      do i = 1, n
        max_d2 = max(max_d2, sum((x(:, i) - x_at_build(:, i))**2))
      end do
      !$omp end parallel do
      if (max_d2 > (0.5_dp * skin)**2) then
        call rebuild()
        if (ierr /= err_none) return
        ng = size(ghost_of)
        n_all = n + ng
        deallocate(xa, rho_all)
        allocate(xa(3, n_all), rho_all(n_all))
      end if
      call place(n, x, ng, xa)

      ! lists are stored by position in the space-filling order (module neighbours)
      !$omp parallel do default(none) private(ip, jj, j, d, r2) schedule(static) &
      !$omp   shared(n, nbr_rank, nbr_start, nbr_list, nbr_order, rho_all, m, w0, xa, h)
      do i = 1, n
        ip = nbr_rank(i)
        rho_all(i) = m(i) * w0
        do jj = nbr_start(ip), nbr_start(ip + 1) - 1
          j = nbr_order(nbr_list(jj))
          d = xa(:, i) - xa(:, j)
          r2 = d(1)**2 + d(2)**2 + d(3)**2
          rho_all(i) = rho_all(i) + m(orig(j)) * kernel_w(r2, h)
        end do
      end do
      !$omp end parallel do
      do j = 1, ng
        rho_all(n + j) = rho_all(ghost_of(j))
      end do

      !$omp parallel do default(none) private(ip, jj, j, d, r2, g) schedule(static) &
      !$omp   shared(n, nbr_rank, nbr_start, nbr_list, nbr_order, acc, xa, h, c2, m, rho_all, v, x, &
      !$omp          keep, dt)
      do i = 1, n
        ip = nbr_rank(i)
        acc(:, i) = 0.0_dp
        do jj = nbr_start(ip), nbr_start(ip + 1) - 1
          j = nbr_order(nbr_list(jj))
          d = xa(:, i) - xa(:, j)
          r2 = d(1)**2 + d(2)**2 + d(3)**2
          g = kernel_grad_factor(r2, h)
          acc(:, i) = acc(:, i) - c2 * m(orig(j)) * (1.0_dp / rho_all(i) + 1.0_dp / rho_all(j)) * g * d
        end do
        v(:, i) = keep * (v(:, i) + dt * acc(:, i))
        x(:, i) = x(:, i) + dt * v(:, i)
      end do
      !$omp end parallel do
    end do

    rho = rho_all(1:n)
    mean = sum(rho) / n
    rel_std = sqrt(sum((rho - mean)**2) / n) / mean
    call nbr_invalidate()

  contains

    pure integer(i4) function orig(k)
      integer(i4), intent(in) :: k
      if (k <= n) then
        orig = k
      else
        orig = ghost_of(k - n)
      end if
    end function orig

    !> Wraps x into the box, collects the ghosts and builds the lists over particles + ghosts.
    subroutine rebuild()
      real(dp) :: r_list, s(3)
      integer(i4) :: a, b, cc, count_g, pass
      real(dp), allocatable :: xall(:, :)
      r_list = r_support + skin
      x = modulo(x, box)
      do pass = 1, 2
        count_g = 0
        do i = 1, n
          do a = -1, 1
            do b = -1, 1
              do cc = -1, 1
                if (a == 0 .and. b == 0 .and. cc == 0) cycle
                s = [real(a, dp), real(b, dp), real(cc, dp)] * box
                if (all(x(:, i) + s > -r_list .and. x(:, i) + s < box + r_list)) then
                  count_g = count_g + 1
                  if (pass == 2) then
                    ghost_of(count_g) = i
                    ghost_shift(:, count_g) = s
                  end if
                end if
              end do
            end do
          end do
        end do
        if (pass == 1) then
          if (allocated(ghost_of)) deallocate(ghost_of, ghost_shift)
          allocate(ghost_of(count_g), ghost_shift(3, count_g))
        end if
      end do
      allocate(xall(3, n + count_g))
      call place(n, x, count_g, xall)
      call nbr_build(n + count_g, xall, r_list, ierr)
      if (ierr /= err_none) then
        call nbr_invalidate()
        return
      end if
      if (allocated(x_at_build)) deallocate(x_at_build)
      x_at_build = x
    end subroutine rebuild

  end subroutine relax_periodic

  !> Positions of the particles followed by their ghosts.
  subroutine place(n, x, ng, xa)
    integer(i4), intent(in) :: n, ng
    real(dp), intent(in) :: x(3, n)
    real(dp), intent(out) :: xa(3, n + ng)
    integer(i4) :: k
    xa(:, 1:n) = x
    !$omp parallel do default(none) shared(n, ng, x, xa, ghost_of, ghost_shift) schedule(static)
    do k = 1, ng
      xa(:, n + k) = x(:, ghost_of(k)) + ghost_shift(:, k)
    end do
    !$omp end parallel do
  end subroutine place

end module relaxation
