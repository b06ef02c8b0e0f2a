"""Tension distribution for one wrench: closed form for one redundant cable, a QP otherwise.

The cables must exert ``wrench`` (N) on the mass: ``A t = wrench`` with ``A = -J^T`` (3 x n),
``t`` within per-cable bounds ``[lo, hi]`` (the tension limits, narrowed by a rate limit where
one is given). Among the tensions that do it, the one nearest ``prefer`` (mid-range by default:
the most margin to both limits) is returned:

* one redundant cable (n = 4 in 3-D): the solutions form a line ``t_p + s k`` and the bounds an
  interval of ``s``; the answer is closed form (:func:`tension_line`, :func:`feasible_interval`);
* any other count: the QP ``min 1/2 |t - prefer|^2`` s.t. ``A t = wrench`` (an equality
  constraint, exact to round-off) and the bounds, solved by :data:`QP_SOLVER` through
  ``qpsolvers`` (quadprog: a dual active-set method, exact on these small dense problems).

Where no tensions within the bounds produce ``wrench`` it is projected to the nearest wrench
that some do: ``min |A t - wrench|^2 + eps |t - prefer|^2`` within the bounds (the small
``eps`` = :data:`TIE_BREAK` picks the tensions nearest ``prefer`` among those that do it
equally well). :class:`Distribution` says what was produced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

QP_SOLVER = "quadprog"
TIE_BREAK = 1e-6  # eps of the projection QP (|A|^2 is about n)
EXACT_TOL = 1e-9  # N: a QP answer further than this from the wrench is not taken as exact


@dataclass(frozen=True)
class Distribution:
    """Tensions (N) for a wrench and the ``wrench`` (N) they produce: the one asked for when
    ``feasible``, else the one scaled back or projected to (``wrench_error``: how far from
    the one asked for, N)."""

    tensions: np.ndarray
    wrench: np.ndarray
    feasible: bool
    wrench_error: float


def tension_line(jac: np.ndarray, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For one redundant cable (n = 4): every ``t`` with ``-J^T t = wrench`` is ``t_p + s k``.

    Returns the least-norm ``t_p`` (..., 4) and the unit null vector ``k`` (..., 4) of ``J^T``.
    Batched over leading axes.
    """
    jt = -np.swapaxes(jac, -1, -2)  # (..., 3, 4)
    t_p = np.einsum("...ij,...j->...i", np.linalg.pinv(jt), wrench)
    return t_p, np.linalg.svd(jt)[2][..., -1, :]


def feasible_interval(t_p: np.ndarray, k: np.ndarray, lo: ArrayLike,
                      hi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The interval of ``s`` keeping ``t_p + s k`` within [lo, hi] (empty when s_lo > s_hi);
    ``lo`` and ``hi`` are scalars or per-cable arrays."""
    safe = np.where(np.abs(k) < 1e-12, 1e-12, k)
    a = (lo - t_p) / safe
    b = (hi - t_p) / safe
    return np.max(np.minimum(a, b), axis=-1), np.min(np.maximum(a, b), axis=-1)


def _qp(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
        a: np.ndarray | None = None, b: np.ndarray | None = None) -> np.ndarray | None:
    from qpsolvers import solve_qp  # imported on first use: the 4-cable path never needs it

    return solve_qp(p, q, A=a, b=b, lb=lo, ub=hi, solver=QP_SOLVER)


def solve_tensions(a: np.ndarray, wrench: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   prefer: np.ndarray) -> np.ndarray | None:
    """The QP: tensions nearest ``prefer`` with ``a t = wrench`` within [lo, hi]; None where no
    tensions do it (infeasible)."""
    n = a.shape[1]
    t = _qp(np.eye(n), -prefer, lo, hi, a, wrench)
    if t is None or not np.all(np.isfinite(t)):
        return None
    if np.max(np.abs(a @ t - wrench)) > EXACT_TOL * max(1.0, float(np.max(np.abs(wrench)))):
        return None
    return np.clip(t, lo, hi)  # the bounds hold to round-off; make them exact


def project_wrench(a: np.ndarray, wrench: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   prefer: np.ndarray) -> np.ndarray:
    """Tensions within [lo, hi] whose wrench ``a t`` is nearest ``wrench`` (a bounded
    least-squares QP, ties broken towards ``prefer``)."""
    n = a.shape[1]
    t = _qp(a.T @ a + TIE_BREAK * np.eye(n), -(a.T @ wrench + TIE_BREAK * prefer), lo, hi)
    if t is None:  # cannot happen for a non-empty box; a solver failure is a bug
        raise RuntimeError(f"{QP_SOLVER} found no tensions within the bounds [{lo}, {hi}]")
    return np.clip(t, lo, hi)


def _exact(jac: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           prefer: np.ndarray) -> np.ndarray | None:
    """Tensions nearest ``prefer`` producing ``w`` exactly within [lo, hi], or None."""
    if jac.shape[0] != 4:
        return solve_tensions(-jac.T, w, lo, hi, prefer)
    t_p, k = tension_line(jac, w)
    s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
    if not s_lo <= s_hi:
        return None
    s = np.clip(np.einsum("i,i->", prefer - t_p, k), s_lo, s_hi)
    return np.clip(t_p + s * k, lo, hi)


def distribute(jac: np.ndarray, wrench: ArrayLike, lo: ArrayLike, hi: ArrayLike,
               prefer: ArrayLike | None = None) -> Distribution:
    """Tensions (n,) within [lo, hi] (scalars or per-cable) producing ``wrench`` (3,) on the
    mass at the cable directions ``jac`` (n, 3), nearest ``prefer`` (default mid-range);
    projected to the nearest producible wrench where none does. See the module docstring."""
    jac = np.asarray(jac, dtype=np.float64)
    w = np.asarray(wrench, dtype=np.float64)
    n = jac.shape[0]
    if jac.shape != (n, 3) or w.shape != (3,):
        raise ValueError(f"expected a (n, 3) Jacobian and a 3-D wrench, got {jac.shape} and "
                         f"{w.shape}")
    lo_v = np.broadcast_to(np.asarray(lo, dtype=np.float64), (n,))
    hi_v = np.broadcast_to(np.asarray(hi, dtype=np.float64), (n,))
    if not np.all(lo_v <= hi_v):
        raise ValueError(f"tension bounds are empty: lo {lo_v} above hi {hi_v}")
    pref = 0.5 * (lo_v + hi_v) if prefer is None else np.broadcast_to(
        np.asarray(prefer, dtype=np.float64), (n,))
    t = _exact(jac, w, lo_v, hi_v, pref)
    if t is not None:
        return Distribution(t, w.copy(), True, 0.0)
    a = -jac.T
    t = project_wrench(a, w, lo_v, hi_v, pref)
    made = a @ t
    return Distribution(t, made, False, float(np.linalg.norm(made - w)))
