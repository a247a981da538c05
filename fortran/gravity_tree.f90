!> Self-gravity: an OpenMP Barnes & Hut (1986) octree with monopole + quadrupole moments, walked
!> once per leaf group with shared interaction lists (Barnes 1990), and the kernel-softened pair
!> force of Sugiura et al. 2018, Eq. (7):
!>     g_ij = -G m_hat_j (x_i - x_j) / |x_i - x_j|^3,  m_hat_j = m_j f(|x_i - x_j| / h),
!> with f the kernel-enclosed mass fraction of the (tapered, truncated) Gaussian kernel of module
!> kernel, Q its support in units of h, E = exp(-Q^2), K = 4 pi C its normalisation:
!>     f(q) / q^3 = K [(sqrt(pi)/4) g(q) / q^3 - E ((1 + Q^2) / 3 - q^2 / 5)]   (q < Q),
!>     g(q) = erf(q) - (2 q / sqrt(pi)) exp(-q^2),   and f = 1 beyond Q.
!> The matching potential is phi_ij = -G m_j P(q) / h with, for q < Q,
!>     P(q) = 1/Q + K [(sqrt(pi)/4) (erf(q)/q - erf(Q)/Q)
!>                     - E ((1 + Q^2) (Q^2 - q^2) / 6 - (Q^4 - q^4) / 20)],
!> and P = 1/q beyond,
!> so that -dphi/dr is the force above, exactly Newtonian beyond Q h.
!>
!> Tree: built top-down by in-place octant partition of a permutation (tasks for big nodes), so
!> its depth adapts to the particles and far-flung particles cost no memory; a node with all its
!> particles in one octant is shrunk rather than split, so every internal node has >= 2 children
!> and there are < 2N nodes. Leaves hold at most leaf_size particles and are the walk's groups.
!> Opening criterion (Barnes-Hut with the node's b_max, Salmon & Warren 1994): a node is used as
!> a multipole for a group of radius r_g at distance d (from the group's centre to the node's
!> centre of mass) only if d > b_max / theta + r_g and d - r_g - b_max > Q h, i.e. no particle of
!> the node is inside any group particle's softening radius, where the multipole is Newtonian.
!> Near interactions use tables of f(q)/q^3 and P(q) in q^2 (linear interpolation, relative error
!> < 1e-7), so the particle loops contain no erf and vectorise.
module gravity_tree
  use kinds, only: dp, i4, i8
  use errors, only: err_none, err_allocation
  use constants, only: g_newton, pi, sqrt_pi
  use kernel, only: kernel_support, kernel_constants
  use omp_lib, only: omp_get_wtime
  use timers, only: timer_seconds, t_gravity_build, t_gravity_walk
  implicit none
  private
  public :: gravity_set_parameters, gravity_tree_accelerations, gravity_direct, &
            gravity_softening, gravity_tree_stats, gravity_tree_seconds

  real(dp), save :: opening_angle = 0.5_dp
  integer(i4), save :: leaf_size = 16
  integer(i4), parameter :: max_depth = 60
  integer(i4), parameter :: task_threshold = 4096

  ! softening tables on a uniform grid of s = q^2 in [0, Q^2]
  integer(i4), parameter :: n_table = 8192
  real(dp), save :: table_force(0:n_table), table_potential(0:n_table)
  real(dp), save :: table_q = -1.0_dp, table_inv_ds = 0.0_dp, table_e = 0.0_dp, table_c = 0.0_dp

  ! tree (arrays over nodes)
  integer(i4), save :: n_nodes = 0, n_leaves = 0
  real(dp), allocatable, save :: node_com(:, :), node_mass(:), node_quad(:, :), node_bmax(:)
  integer(i4), allocatable, save :: node_child(:, :), node_nchild(:), node_lo(:), node_hi(:)
  integer(i4), allocatable, save :: leaves(:), perm(:), perm_tmp(:)
  real(dp), allocatable, save :: xs(:, :), ms(:)

  !> statistics of the last call: nodes, leaves, particle-particle and particle-node interactions
  integer(i8), save :: gravity_tree_stats(4) = 0
  !> wall-clock seconds of the last call: tree build, walk
  real(dp), save :: gravity_tree_seconds(2) = 0.0_dp

contains

  subroutine gravity_set_parameters(theta, leaf)
    real(dp), intent(in) :: theta
    integer(i4), intent(in) :: leaf
    opening_angle = theta
    leaf_size = max(1, leaf)
  end subroutine gravity_set_parameters

  !> g(q) / q^3, with its series near 0 where the difference cancels.
  pure real(dp) function g_over_q3(q) result(r)
    real(dp), intent(in) :: q
    real(dp) :: term, fact
    integer :: k
    if (q < 0.5_dp) then
      r = 0.0_dp
      fact = 1.0_dp
      do k = 1, 14
        fact = fact * k
        term = 2.0_dp * k / (fact * (2 * k + 1)) * q**(2 * k - 2)
        if (mod(k, 2) == 0) term = -term
        r = r + term
      end do
      r = 2.0_dp / sqrt_pi * r
    else
      r = (erf(q) - 2.0_dp * q / sqrt_pi * exp(-q * q)) / q**3
    end if
  end function g_over_q3

  !> Exact softening functions: fq3 = f(q) / q^3 and pot = P(q) (see header), at q = r / h, for
  !> the kernel of support q_support with constants e = exp(-Q^2) and c (module kernel).
  pure elemental subroutine gravity_softening(q, q_support, e, c, fq3, pot)
    real(dp), intent(in) :: q, q_support, e, c
    real(dp), intent(out) :: fq3, pot
    real(dp) :: k, qs
    k = 4.0_dp * pi * c
    qs = q_support
    if (q >= qs) then
      fq3 = 1.0_dp / q**3
      pot = 1.0_dp / q
    else
      fq3 = k * (0.25_dp * sqrt_pi * g_over_q3(q) - e * ((1.0_dp + qs * qs) / 3.0_dp - q * q / 5.0_dp))
      pot = 1.0_dp / qs - k * e * ((1.0_dp + qs * qs) * (qs * qs - q * q) / 6.0_dp &
                                   - (qs**4 - q**4) / 20.0_dp)
      if (q > 1.0e-8_dp) then
        pot = pot + k * 0.25_dp * sqrt_pi * (erf(q) / q - erf(qs) / qs)
      else
        pot = pot + k * 0.25_dp * sqrt_pi * (2.0_dp / sqrt_pi - erf(qs) / qs)
      end if
    end if
  end subroutine gravity_softening

  subroutine ensure_tables()
    integer(i4) :: k
    real(dp) :: q, qs, e, c
    call kernel_constants(qs, e, c)
    if (table_q == qs) return
    table_q = qs
    table_e = e
    table_c = c
    table_inv_ds = n_table / table_q**2
    do k = 0, n_table
      q = sqrt(real(k, dp) / table_inv_ds)
      call gravity_softening(min(q, table_q * (1.0_dp - 1.0e-15_dp)), table_q, e, c, &
                             table_force(k), table_potential(k))
    end do
  end subroutine ensure_tables

  !> O(N^2) reference with the exact softening: acc (m s^-2) and potential (J kg^-1).
  subroutine gravity_direct(n, x, m, h, acc, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), m(n), h
    real(dp), intent(out) :: acc(3, n), pot(n)
    real(dp) :: dx(3), r, fq3, p, a(3), phi, qs, e, c
    integer(i4) :: i, j
    call kernel_constants(qs, e, c)
    !$omp parallel do default(none) schedule(dynamic, 16) private(dx, r, fq3, p, a, phi, j) &
    !$omp   shared(n, x, m, h, qs, e, c, acc, pot)
    do i = 1, n
      a = 0.0_dp
      phi = 0.0_dp
      do j = 1, n
        if (j == i) cycle
        dx = x(:, i) - x(:, j)
        r = sqrt(sum(dx * dx))
        call gravity_softening(r / h, qs, e, c, fq3, p)
        a = a - g_newton * m(j) * fq3 / h**3 * dx        ! Eq. (7)
        phi = phi - g_newton * m(j) * p / h
      end do
      acc(:, i) = a
      pot(i) = phi
    end do
    !$omp end parallel do
  end subroutine gravity_direct

  !> Tree gravity: accelerations (m s^-2) and potentials (J kg^-1, self-interaction excluded).
  !> ierr: err_none, or err_allocation (module errors) when the tree's arrays cannot be
  !> allocated (acc and pot are then not computed).
  subroutine gravity_tree_accelerations(n, x, m, h, acc, pot, ierr)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), m(n), h
    real(dp), intent(out) :: acc(3, n), pot(n)
    integer(i4), intent(out) :: ierr
    real(dp) :: t0, t1
    ierr = err_none
    call ensure_tables()
    if (n == 0) return
    t0 = omp_get_wtime()
    call build_tree(n, x, m, ierr)
    if (ierr /= err_none) return
    t1 = omp_get_wtime()
    call walk_tree(n, h, acc, pot)
    gravity_tree_seconds = [t1 - t0, omp_get_wtime() - t1]
    timer_seconds(t_gravity_build) = timer_seconds(t_gravity_build) + gravity_tree_seconds(1)
    timer_seconds(t_gravity_walk) = timer_seconds(t_gravity_walk) + gravity_tree_seconds(2)
  end subroutine gravity_tree_accelerations

  ! ---------------------------------------------------------------------------------------------
  ! Tree construction

  subroutine build_tree(n, x, m, ierr)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: x(3, n), m(n)
    integer(i4), intent(out) :: ierr
    real(dp) :: lo(3), hi(3), centre(3), half
    integer(i4) :: i, root
    integer :: stat1, stat2

    ierr = err_none
    if (allocated(perm)) then
      if (size(perm) /= n) call release_tree()
    end if
    if (.not. allocated(perm)) then
      ! perm last: it marks the whole set as allocated
      allocate(perm_tmp(n), xs(3, n), ms(n), leaves(n), stat=stat1)
      allocate(node_com(3, 2 * n), node_mass(2 * n), node_quad(6, 2 * n), node_bmax(2 * n), &
               node_child(8, 2 * n), node_nchild(2 * n), node_lo(2 * n), node_hi(2 * n), &
               perm(n), stat=stat2)
      if (stat1 /= 0 .or. stat2 /= 0) then
        call release_tree()
        ierr = err_allocation
        return
      end if
    end if
    lo = minval(x, dim=2)
    hi = maxval(x, dim=2)
    centre = 0.5_dp * (lo + hi)
    half = 0.5_dp * maxval(hi - lo) * (1.0_dp + 1.0e-12_dp) + tiny(1.0_dp)
    !$omp parallel do default(none) shared(n, perm) schedule(static)
    do i = 1, n
      perm(i) = i
    end do
    !$omp end parallel do
    n_nodes = 0
    n_leaves = 0
    root = new_node()
    !$omp parallel default(none) shared(root, n, centre, half, x, m)
    !$omp single
    call build_node(root, 1, n, centre, half, 0, x, m)
    !$omp end single
    !$omp end parallel
    !$omp parallel do default(none) shared(n, xs, ms, x, m, perm) schedule(static)
    do i = 1, n
      xs(:, i) = x(:, perm(i))
      ms(i) = m(perm(i))
    end do
    !$omp end parallel do
    gravity_tree_stats(1) = n_nodes
    gravity_tree_stats(2) = n_leaves
  end subroutine build_tree

  !> Deallocates the tree's arrays, each one that is allocated (after a failed allocation some
  !> may be and others not).
  subroutine release_tree()
    if (allocated(perm)) deallocate(perm)
    if (allocated(perm_tmp)) deallocate(perm_tmp)
    if (allocated(xs)) deallocate(xs)
    if (allocated(ms)) deallocate(ms)
    if (allocated(leaves)) deallocate(leaves)
    if (allocated(node_com)) deallocate(node_com)
    if (allocated(node_mass)) deallocate(node_mass)
    if (allocated(node_quad)) deallocate(node_quad)
    if (allocated(node_bmax)) deallocate(node_bmax)
    if (allocated(node_child)) deallocate(node_child)
    if (allocated(node_nchild)) deallocate(node_nchild)
    if (allocated(node_lo)) deallocate(node_lo)
    if (allocated(node_hi)) deallocate(node_hi)
  end subroutine release_tree

  integer(i4) function new_node() result(id)
    !$omp atomic capture
    n_nodes = n_nodes + 1
    id = n_nodes
    !$omp end atomic
  end function new_node

  recursive subroutine build_node(inode, lo, hi, centre_in, half_in, depth_in, x, m)
    integer(i4), intent(in) :: inode, lo, hi, depth_in
    real(dp), intent(in) :: centre_in(3), half_in
    real(dp), intent(in) :: x(:, :), m(:)
    integer(i4) :: counts(0:7), start(0:7), oct, p, k, nonempty, child, depth, id
    real(dp) :: centre(3), half, child_centre(3, 0:7)
    integer(i4) :: children(8), nchild

    centre = centre_in
    half = half_in
    depth = depth_in
    node_lo(inode) = lo
    node_hi(inode) = hi
    nchild = 0
    do
      if (hi - lo + 1 <= leaf_size .or. depth >= max_depth) exit
      counts = 0
      do p = lo, hi
        oct = octant(x(:, perm(p)), centre)
        counts(oct) = counts(oct) + 1
      end do
      nonempty = count(counts > 0)
      do k = 0, 7
        child_centre(:, k) = centre + 0.5_dp * half * [merge(1.0_dp, -1.0_dp, btest(k, 0)), &
                                                       merge(1.0_dp, -1.0_dp, btest(k, 1)), &
                                                       merge(1.0_dp, -1.0_dp, btest(k, 2))]
      end do
      if (nonempty == 1) then
        ! all in one octant: shrink the cube instead of making a chain of one-child nodes
        centre = child_centre(:, maxloc(counts, 1) - 1)
        half = 0.5_dp * half
        depth = depth + 1
        cycle
      end if
      start(0) = lo
      do k = 1, 7
        start(k) = start(k - 1) + counts(k - 1)
      end do
      do p = lo, hi
        oct = octant(x(:, perm(p)), centre)
        perm_tmp(start(oct)) = perm(p)
        start(oct) = start(oct) + 1
      end do
      perm(lo:hi) = perm_tmp(lo:hi)
      p = lo
      do k = 0, 7
        if (counts(k) == 0) cycle
        id = new_node()
        nchild = nchild + 1
        children(nchild) = id
        if (counts(k) > task_threshold) then
          !$omp task default(none) firstprivate(id, p, k) shared(x, m, child_centre, counts, half, depth)
          call build_node(id, p, p + counts(k) - 1, child_centre(:, k), 0.5_dp * half, depth + 1, x, m)
          !$omp end task
        else
          call build_node(id, p, p + counts(k) - 1, child_centre(:, k), 0.5_dp * half, depth + 1, x, m)
        end if
        p = p + counts(k)
      end do
      exit
    end do
    !$omp taskwait
    node_nchild(inode) = nchild
    node_child(:, inode) = 0
    if (nchild == 0) then
      call leaf_moments(inode, x, m)
      !$omp atomic capture
      n_leaves = n_leaves + 1
      child = n_leaves
      !$omp end atomic
      leaves(child) = inode
    else
      node_child(1:nchild, inode) = children(1:nchild)
      call internal_moments(inode)
    end if
  end subroutine build_node

  pure integer(i4) function octant(xp, centre)
    real(dp), intent(in) :: xp(3), centre(3)
    octant = merge(1, 0, xp(1) > centre(1)) + merge(2, 0, xp(2) > centre(2)) &
             + merge(4, 0, xp(3) > centre(3))
  end function octant

  subroutine leaf_moments(inode, x, m)
    integer(i4), intent(in) :: inode
    real(dp), intent(in) :: x(:, :), m(:)
    real(dp) :: mass, com(3), d(3), quad(6), bmax
    integer(i4) :: p, i
    mass = 0.0_dp
    com = 0.0_dp
    do p = node_lo(inode), node_hi(inode)
      i = perm(p)
      mass = mass + m(i)
      com = com + m(i) * x(:, i)
    end do
    com = com / mass
    quad = 0.0_dp
    bmax = 0.0_dp
    do p = node_lo(inode), node_hi(inode)
      i = perm(p)
      d = x(:, i) - com
      call add_quadrupole(quad, m(i), d)
      bmax = max(bmax, sqrt(sum(d * d)))
    end do
    node_mass(inode) = mass
    node_com(:, inode) = com
    node_quad(:, inode) = quad
    node_bmax(inode) = bmax
  end subroutine leaf_moments

  subroutine internal_moments(inode)
    integer(i4), intent(in) :: inode
    real(dp) :: mass, com(3), d(3), quad(6), bmax
    integer(i4) :: k, c
    mass = 0.0_dp
    com = 0.0_dp
    do k = 1, node_nchild(inode)
      c = node_child(k, inode)
      mass = mass + node_mass(c)
      com = com + node_mass(c) * node_com(:, c)
    end do
    com = com / mass
    quad = 0.0_dp
    bmax = 0.0_dp
    do k = 1, node_nchild(inode)
      c = node_child(k, inode)
      d = node_com(:, c) - com
      quad = quad + node_quad(:, c)
      call add_quadrupole(quad, node_mass(c), d)       ! parallel-axis theorem
      bmax = max(bmax, sqrt(sum(d * d)) + node_bmax(c))
    end do
    node_mass(inode) = mass
    node_com(:, inode) = com
    node_quad(:, inode) = quad
    node_bmax(inode) = bmax
  end subroutine internal_moments

  !> Adds the traceless quadrupole m (3 d d^T - |d|^2 I) (xx, yy, zz, xy, xz, yz).
  pure subroutine add_quadrupole(quad, mass, d)
    real(dp), intent(inout) :: quad(6)
    real(dp), intent(in) :: mass, d(3)
    real(dp) :: d2
    d2 = sum(d * d)
    quad(1) = quad(1) + mass * (3.0_dp * d(1) * d(1) - d2)
    quad(2) = quad(2) + mass * (3.0_dp * d(2) * d(2) - d2)
    quad(3) = quad(3) + mass * (3.0_dp * d(3) * d(3) - d2)
    quad(4) = quad(4) + mass * 3.0_dp * d(1) * d(2)
    quad(5) = quad(5) + mass * 3.0_dp * d(1) * d(3)
    quad(6) = quad(6) + mass * 3.0_dp * d(2) * d(3)
  end subroutine add_quadrupole

  ! ---------------------------------------------------------------------------------------------
  ! Tree walk: one walk per leaf group, then vectorisable loops over the shared lists

  subroutine walk_tree(n, h, acc, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: h
    real(dp), intent(out) :: acc(3, n), pot(n)
    integer(i4), allocatable :: stack(:), direct_lo(:), direct_hi(:), cell_id(:)
    integer(i4) :: ileaf, group, top, node, n_cells, n_direct, k, p, glo, ghi
    real(dp) :: gc(3), rg, d(3), dist, q_h, inv_h, inv_h3, gmin(3), gmax(3)
    integer(i8) :: pp_count, pn_count

    q_h = kernel_support() * h
    inv_h = 1.0_dp / h
    inv_h3 = inv_h**3
    pp_count = 0
    pn_count = 0
    !$omp parallel default(none) private(stack, direct_lo, direct_hi, cell_id, ileaf, group, top, node, &
    !$omp   n_cells, n_direct, k, p, glo, ghi, gc, rg, d, dist, gmin, gmax) &
    !$omp   shared(n_leaves, leaves, node_lo, node_hi, node_com, node_bmax, node_nchild, node_child, &
    !$omp          xs, perm, opening_angle, q_h, inv_h, inv_h3, acc, pot) &
    !$omp   reduction(+:pp_count, pn_count)
    allocate(stack(8 * max_depth + 64), direct_lo(256), direct_hi(256), cell_id(1024))
    !$omp do schedule(dynamic, 4)
    do ileaf = 1, n_leaves
      group = leaves(ileaf)
      glo = node_lo(group)
      ghi = node_hi(group)
      gmin = minval(xs(:, glo:ghi), dim=2)
      gmax = maxval(xs(:, glo:ghi), dim=2)
      gc = 0.5_dp * (gmin + gmax)
      rg = 0.5_dp * sqrt(sum((gmax - gmin)**2))
      n_cells = 0
      n_direct = 0
      top = 1
      stack(1) = 1
      do while (top > 0)
        node = stack(top)
        top = top - 1
        d = node_com(:, node) - gc
        dist = sqrt(sum(d * d))
        if (node /= group .and. dist > node_bmax(node) / opening_angle + rg .and. &
            dist - rg - node_bmax(node) > q_h) then
          if (n_cells == size(cell_id)) call grow(cell_id)
          n_cells = n_cells + 1
          cell_id(n_cells) = node
        else if (node_nchild(node) == 0) then
          if (n_direct == size(direct_lo)) then
            call grow(direct_lo)
            call grow(direct_hi)
          end if
          n_direct = n_direct + 1
          direct_lo(n_direct) = node_lo(node)
          direct_hi(n_direct) = node_hi(node)
        else
          do k = 1, node_nchild(node)
            top = top + 1
            if (top > size(stack)) call grow(stack)
            stack(top) = node_child(k, node)
          end do
        end if
      end do
      do p = glo, ghi
        call group_member_sum(p, n_cells, cell_id, n_direct, direct_lo, direct_hi, inv_h, inv_h3, &
                              acc(:, perm(p)), pot(perm(p)))
      end do
      pn_count = pn_count + int(n_cells, i8) * (ghi - glo + 1)
      do k = 1, n_direct
        pp_count = pp_count + int(direct_hi(k) - direct_lo(k) + 1, i8) * (ghi - glo + 1)
      end do
    end do
    !$omp end do
    deallocate(stack, direct_lo, direct_hi, cell_id)
    !$omp end parallel
    gravity_tree_stats(3) = pp_count
    gravity_tree_stats(4) = pn_count
  end subroutine walk_tree

  subroutine grow(a)
    integer(i4), allocatable, intent(inout) :: a(:)
    integer(i4), allocatable :: b(:)
    allocate(b(2 * size(a)))
    b(1:size(a)) = a
    call move_alloc(b, a)
  end subroutine grow

  !> Acceleration and potential of sorted particle p from the group's interaction lists.
  subroutine group_member_sum(p, n_cells, cell_id, n_direct, direct_lo, direct_hi, inv_h, inv_h3, &
                              a_out, phi_out)
    integer(i4), intent(in) :: p, n_cells, cell_id(:), n_direct, direct_lo(:), direct_hi(:)
    real(dp), intent(in) :: inv_h, inv_h3
    real(dp), intent(out) :: a_out(3), phi_out
    real(dp) :: xi(3), ax, ay, az, phi, dx, dy, dz, r2, rinv, rinv2, rinv3, s, t, w, fq3, pq
    real(dp) :: qxx, qyy, qzz, qxy, qxz, qyz, qd(3), dqd, mass, inv_h2, q2max, rinv5
    integer(i4) :: k, j, c, idx

    xi = xs(:, p)
    ax = 0.0_dp
    ay = 0.0_dp
    az = 0.0_dp
    phi = 0.0_dp
    inv_h2 = inv_h * inv_h
    q2max = table_q * table_q
    do k = 1, n_direct
      !$omp simd private(dx, dy, dz, r2, s, t, idx, w, fq3, pq, rinv) reduction(+:ax, ay, az, phi)
      do j = direct_lo(k), direct_hi(k)
        dx = xi(1) - xs(1, j)
        dy = xi(2) - xs(2, j)
        dz = xi(3) - xs(3, j)
        r2 = dx * dx + dy * dy + dz * dz
        s = r2 * inv_h2
        t = min(s, q2max) * table_inv_ds
        idx = min(int(t), n_table - 1)
        w = t - idx
        rinv = 1.0_dp / sqrt(max(s, q2max))     ! used only where s >= q2max
        fq3 = merge(table_force(idx) + w * (table_force(idx + 1) - table_force(idx)), &
                    rinv * rinv * rinv, s < q2max)
        pq = merge(table_potential(idx) + w * (table_potential(idx + 1) - table_potential(idx)), &
                   rinv, s < q2max)
        ! the particle itself (r = 0) exerts no force (dx = 0); its potential is removed below
        ax = ax - ms(j) * fq3 * dx                        ! Eq. (7), softened
        ay = ay - ms(j) * fq3 * dy
        az = az - ms(j) * fq3 * dz
        phi = phi - ms(j) * pq
      end do
    end do
    ! remove the self-potential, P(0), which the loop above included once
    phi = phi + ms(p) * table_potential(0)
    ax = ax * inv_h3
    ay = ay * inv_h3
    az = az * inv_h3
    phi = phi * inv_h
    do k = 1, n_cells
      c = cell_id(k)
      dx = xi(1) - node_com(1, c)
      dy = xi(2) - node_com(2, c)
      dz = xi(3) - node_com(3, c)
      r2 = dx * dx + dy * dy + dz * dz
      rinv2 = 1.0_dp / r2
      rinv = sqrt(rinv2)
      rinv3 = rinv * rinv2
      rinv5 = rinv3 * rinv2
      mass = node_mass(c)
      qxx = node_quad(1, c); qyy = node_quad(2, c); qzz = node_quad(3, c)
      qxy = node_quad(4, c); qxz = node_quad(5, c); qyz = node_quad(6, c)
      qd(1) = qxx * dx + qxy * dy + qxz * dz
      qd(2) = qxy * dx + qyy * dy + qyz * dz
      qd(3) = qxz * dx + qyz * dy + qzz * dz
      dqd = qd(1) * dx + qd(2) * dy + qd(3) * dz
      ax = ax - mass * rinv3 * dx + qd(1) * rinv5 - 2.5_dp * dqd * rinv5 * rinv2 * dx
      ay = ay - mass * rinv3 * dy + qd(2) * rinv5 - 2.5_dp * dqd * rinv5 * rinv2 * dy
      az = az - mass * rinv3 * dz + qd(3) * rinv5 - 2.5_dp * dqd * rinv5 * rinv2 * dz
      phi = phi - mass * rinv - 0.5_dp * dqd * rinv5
    end do
    a_out = g_newton * [ax, ay, az]
    phi_out = g_newton * phi
  end subroutine group_member_sum

end module gravity_tree
