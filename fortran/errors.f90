!> Error codes of the kernels. A kernel that cannot go on returns one of these through an integer
!> argument (api: ierr) instead of stopping the program: a stop inside the extension would end
!> the Python interpreter that called it, with the caller's state and files left behind. The
!> Python side (pyexp.sph.KernelError) turns a code into an exception with its message; the
!> numbering is part of the interface (pyexp.sph checks n_errors against its message table).
module errors
  use kinds, only: i4
  implicit none
  private
  public :: err_none, err_too_many_pairs, err_allocation, n_errors

  integer(i4), parameter :: err_none = 0
  !> the neighbour lists would hold more entries than a 32-bit offset can address
  integer(i4), parameter :: err_too_many_pairs = 1
  !> an allocation of a work or list array failed (out of memory)
  integer(i4), parameter :: err_allocation = 2
  integer(i4), parameter :: n_errors = 2
end module errors
