"""numba twin of the joint return mapping :func:`ffdem.laws.constitutive.evaluate`.

The numpy function is the reference (the formulas and their reasons are in
:mod:`ffdem.laws.constitutive`); this loop does the same arithmetic point by
point, in the same order, so that the two agree to the last bits
(tests/laws/test_constitutive.py compares them on random points of every state).
The numpy version builds some twenty (Q,)- and (Q, 3, 3)-sized temporaries per
call; a Newton step evaluates the law at every trial of its line search, and on
the Mohr–Coulomb seed cube the numpy law was the largest cost after the linear
solves (docs/nonlinear.md, "Linear solves inside Newton").

Imported only when numba is installed; ``cache=True`` keeps the compiled code
on disk.
"""

# mypy: ignore-errors

from __future__ import annotations

import numpy as np
from numba import njit

_STICK, _SLIP, _OPEN = 0, 1, 2


@njit(cache=True, nogil=True, boundscheck=False)
def return_mapping(
    kn, ks, tan_phi, tan_psi, cohesion, tensile, res_c, res_t, shear_lim, tension_lim,
    delta, plastic, failed, traction, new_plastic, new_failed, state, opening,
):  # fmt: skip
    """Fill traction (Q, 3), new_plastic (Q, 3), new_failed, state, opening (Q,) (every
    entry written); return the points that slide or open (k,) and their tangents (k, 3, 3).

    The outputs are the caller's (fresh arrays of this size cost page faults:
    :mod:`ffdem.laws.pool`). A sticking point's tangent is ``diag(k_n, k_s, k_s)``
    and is not written: the (Q, 3, 3) array of every point was the largest output
    (the law is bound by memory traffic).
    """
    q = delta.shape[0]
    # Filled from the front, one row per inelastic point: only the pages written
    # are touched; the k rows are copied out at the end.
    tangent = np.empty((q, 3, 3))
    points = np.empty(q, dtype=np.int64)
    k = 0
    for p in range(q):
        knp, ksp, tphi, tpsi = kn[p], ks[p], tan_phi[p], tan_psi[p]
        for i in range(3):
            new_plastic[p, i] = plastic[p, i]
        state[p] = _STICK
        opening[p] = 0.0
        c = res_c[p] if failed[p] else cohesion[p]
        T = res_t[p] if failed[p] else tensile[p]
        sn_tr = knp * (delta[p, 0] - plastic[p, 0])
        ts0 = ksp * (delta[p, 1] - plastic[p, 1])
        ts1 = ksp * (delta[p, 2] - plastic[p, 2])
        qn = np.sqrt(ts0 * ts0 + ts1 * ts1)
        f_peak = qn + sn_tr * tphi - c
        f_tol = 1e-12 * (qn + np.abs(sn_tr) * tphi + c)
        slide = shear_lim[p] and f_peak > f_tol
        H = ksp + knp * tphi * tpsi
        dgamma = (qn + sn_tr * tphi - res_c[p]) / H if slide else 0.0
        sn_ret = sn_tr - knp * tpsi * dgamma
        tlim_ret = res_c[p] - sn_ret * tphi
        t_tol = 1e-9 * (tensile[p] + cohesion[p]) + 1e-12 * (np.abs(sn_tr) + qn)
        if slide:
            open_ = tension_lim[p] and sn_ret > res_t[p] + t_tol
        else:
            open_ = tension_lim[p] and sn_tr > T + t_tol
        if slide and (tlim_ret < 0 or qn <= 1e-300):
            open_ = True
        if open_:
            slide = False
        new_failed[p] = failed[p] or open_ or slide
        if open_:
            for i in range(3):
                for j in range(3):
                    tangent[k, i, j] = 0.0
            _cutoff(p, k, shear_lim[p], tphi, res_c[p], res_t[p], ksp, ts0, ts1, qn, delta,
                    traction, tangent, new_plastic)  # fmt: skip
            points[k] = p
            k += 1
            state[p] = _OPEN
            opening[p] = delta[p, 0] - plastic[p, 0]
        elif slide:
            m0 = ts0 / qn
            m1 = ts1 / qn
            traction[p, 0] = sn_ret
            traction[p, 1] = tlim_ret * m0
            traction[p, 2] = tlim_ret * m1
            new_plastic[p, 0] += dgamma * tpsi
            new_plastic[p, 1] += dgamma * m0
            new_plastic[p, 2] += dgamma * m1
            dsn_dn = knp - knp * tpsi * knp * tphi / H
            a = knp * tpsi * ksp / H
            ds0 = -a * m0
            ds1 = -a * m1
            tangent[k, 0, 0] = dsn_dn
            tangent[k, 0, 1] = ds0
            tangent[k, 0, 2] = ds1
            b = -tphi * dsn_dn
            tangent[k, 1, 0] = m0 * b
            tangent[k, 2, 0] = m1 * b
            s = tlim_ret * ksp / qn
            tangent[k, 1, 1] = m0 * (-tphi * ds0) + s * (1.0 - m0 * m0)
            tangent[k, 1, 2] = m0 * (-tphi * ds1) + s * (0.0 - m0 * m1)
            tangent[k, 2, 1] = m1 * (-tphi * ds0) + s * (0.0 - m1 * m0)
            tangent[k, 2, 2] = m1 * (-tphi * ds1) + s * (1.0 - m1 * m1)
            points[k] = p
            k += 1
            state[p] = _SLIP
        else:
            traction[p, 0] = sn_tr
            traction[p, 1] = ts0
            traction[p, 2] = ts1
    return points[:k].copy(), tangent[:k].copy()


@njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _cutoff(p, k, mc, tphi, cr, tr, ksp, ts0, ts1, qn, delta, traction, tangent, new_plastic):
    """Return of the open point ``p`` onto the tension cut-off (constitutive._cutoff);
    its tangent goes to row ``k`` of ``tangent``."""
    if mc:
        apex = cr / tphi if tphi > 0 else np.inf
        t_star = min(tr, apex)
        cap = max(cr - t_star * tphi, 0.0)
    else:
        t_star = 0.0
        cap = 0.0
    traction[p, 0] = t_star
    traction[p, 1] = 0.0
    traction[p, 2] = 0.0
    # tangent[k] is zero on entry (set by the caller)
    stick = qn <= cap and cap > 0
    if stick:
        traction[p, 1] = ts0
        traction[p, 2] = ts1
        tangent[k, 1, 1] = ksp
        tangent[k, 2, 2] = ksp
    elif cap <= 0:
        new_plastic[p, 1] = delta[p, 1]
        new_plastic[p, 2] = delta[p, 2]
    else:
        m0 = ts0 / qn
        m1 = ts1 / qn
        traction[p, 1] = cap * m0
        traction[p, 2] = cap * m1
        s = cap * ksp / qn
        tangent[k, 1, 1] = s * (1.0 - m0 * m0)
        tangent[k, 1, 2] = s * (0.0 - m0 * m1)
        tangent[k, 2, 1] = s * (0.0 - m1 * m0)
        tangent[k, 2, 2] = s * (1.0 - m1 * m1)
        f = (qn - cap) / ksp
        new_plastic[p, 1] += f * m0
        new_plastic[p, 2] += f * m1
