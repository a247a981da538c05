! The inverse of the 3x3 Bonet-Lok moment mm (Eq. 11) of module sph_solid, or the identity
! (ok = .false.) when it is singular or its Frobenius condition number exceeds
! bl_max_condition: the body of bonet_lok_inverse (the default pass) and part of
! corrected_record (the stress force "corrected"). One text included twice, not one routine
! called twice: with a second call site (or a second, identical routine, which gcc folds into
! the first) gcc stopped inlining bonet_lok_inverse into the default pass, and L's roundings
! there changed by ~4e-16, so that the default was no longer bit for bit what it was.
! Requires in the including procedure: mm(3, 3) (in), inv(3, 3) (out), ok (out), and no other
! declarations after the include line.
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
