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

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

QP_SOLVER = "quadprog"
TIE_BREAK = 1e-6  # eps of the projection QP (|A|^2 is about n)
EXACT_TOL = 1e-9  # N: a QP answer further than this from the wrench is not taken as exact
SINGULAR_TOL = 1e-9  # |null vector| of J^T below this: nearly coplanar cables, use the SVD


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
    Batched over leading axes (pseudo-inverse and SVD: what training and evaluation ran on, so
    their results stay bit for bit; one point goes faster through
    :func:`tension_line_point`).
    """
    jt = -np.swapaxes(jac, -1, -2)  # (..., 3, 4)
    t_p = np.einsum("...ij,...j->...i", np.linalg.pinv(jt), wrench)
    return t_p, np.linalg.svd(jt)[2][..., -1, :]


def tension_line_point(jac: list[list[float]], wrench: list[float]
                       ) -> tuple[list[float], list[float]] | None:
    """:func:`tension_line` for one point, in plain floats, closed form (no numpy call: about
    3 us against 60 for ``pinv`` + ``svd``): ``k`` from the 3 x 3 minors of ``J^T`` (the
    generalised cross product), ``t_p = -J (J^T J)^-1 wrench``; equal to round-off. None where
    the cables are nearly coplanar (take :func:`tension_line` then). ``jac`` is the 4 unit
    vectors, ``wrench`` the 3 components."""
    k, norm = _null_vector(jac, math.sqrt)
    if not norm > SINGULAR_TOL:
        return None
    return _least_norm(jac, wrench), [k_i / norm for k_i in k]


def tension_line_closed(jac: np.ndarray, wrench: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`tension_line_point`'s closed form over a batch (``jac`` (N, 4, 3), ``wrench``
    (N, 3)), the same arithmetic elementwise: ``t_p`` (N, 4), unit ``k`` (N, 4) and whether
    each point is regular (``|k| > SINGULAR_TOL``; elsewhere ``k`` is not to be used)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        columns = np.moveaxis(jac, 0, -1)
        k, norm = _null_vector(columns, np.sqrt)
        t_p = _least_norm(columns, np.moveaxis(wrench, 0, -1))
        return np.stack(t_p, axis=-1), np.stack(k, axis=-1) / norm[:, None], norm > SINGULAR_TOL


def _null_vector(jac: Any, sqrt: Callable[[Any], Any]) -> tuple[list[Any], Any]:
    """The null vector ``k`` of ``J^T`` before normalising, and ``|k|``; ``jac`` indexes as
    [cable][axis], each entry a float or an array."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (d0, d1, d2) = jac
    # the 3 x 3 minors of J^T, alternating: its null vector
    bc0, bc1, bc2 = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0
    cd0, cd1, cd2 = c1 * d2 - c2 * d1, c2 * d0 - c0 * d2, c0 * d1 - c1 * d0
    bd0, bd1, bd2 = b1 * d2 - b2 * d1, b2 * d0 - b0 * d2, b0 * d1 - b1 * d0
    k0 = b0 * cd0 + b1 * cd1 + b2 * cd2
    k1 = -(a0 * cd0 + a1 * cd1 + a2 * cd2)
    k2 = a0 * bd0 + a1 * bd1 + a2 * bd2
    k3 = -(a0 * bc0 + a1 * bc1 + a2 * bc2)
    return [k0, k1, k2, k3], sqrt(k0 * k0 + k1 * k1 + k2 * k2 + k3 * k3)


def _least_norm(jac: Any, wrench: Any) -> list[Any]:
    """``t_p = -J (J^T J)^-1 wrench``; ``jac`` as in :func:`_null_vector`, ``wrench`` indexes
    as [axis]."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (d0, d1, d2) = jac
    # J^T J = sum of u u^T, symmetric; solve (J^T J) y = wrench by its adjugate
    g00 = a0 * a0 + b0 * b0 + c0 * c0 + d0 * d0
    g01 = a0 * a1 + b0 * b1 + c0 * c1 + d0 * d1
    g02 = a0 * a2 + b0 * b2 + c0 * c2 + d0 * d2
    g11 = a1 * a1 + b1 * b1 + c1 * c1 + d1 * d1
    g12 = a1 * a2 + b1 * b2 + c1 * c2 + d1 * d2
    g22 = a2 * a2 + b2 * b2 + c2 * c2 + d2 * d2
    m00, m01, m02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11
    m11, m12, m22 = g00 * g22 - g02 * g02, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01
    det = g00 * m00 + g01 * m01 + g02 * m02
    w0, w1, w2 = wrench
    y0 = (m00 * w0 + m01 * w1 + m02 * w2) / det
    y1 = (m01 * w0 + m11 * w1 + m12 * w2) / det
    y2 = (m02 * w0 + m12 * w1 + m22 * w2) / det
    return [-(a0 * y0 + a1 * y1 + a2 * y2), -(b0 * y0 + b1 * y1 + b2 * y2),
            -(c0 * y0 + c1 * y1 + c2 * y2), -(d0 * y0 + d1 * y1 + d2 * y2)]


def interval_point(t_p: list[float], k: list[float], lo: list[float], hi: list[float]
                   ) -> tuple[float, float]:
    """:func:`feasible_interval` for one point, in plain floats."""
    s_lo, s_hi = -math.inf, math.inf
    for i in range(len(t_p)):
        ki = k[i]
        safe = ki if ki >= 1e-12 or ki <= -1e-12 else 1e-12
        a, b = (lo[i] - t_p[i]) / safe, (hi[i] - t_p[i]) / safe
        if a > b:
            a, b = b, a
        if a > s_lo:
            s_lo = a
        if b < s_hi:
            s_hi = b
    return s_lo, s_hi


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
    line = tension_line_point(jac.tolist(), w.tolist())
    if line is None:
        t_p, k = tension_line(jac, w)
        s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
        if not s_lo <= s_hi:
            return None
        s = np.clip(np.einsum("i,i->", prefer - t_p, k), s_lo, s_hi)
        return np.clip(t_p + s * k, lo, hi)
    tp, kk = line
    low, high = lo.tolist(), hi.tolist()
    lo_s, hi_s = interval_point(tp, kk, low, high)
    if not lo_s <= hi_s:
        return None
    along = sum((q - a) * b for q, a, b in zip(prefer.tolist(), tp, kk, strict=True))
    along = lo_s if along < lo_s else hi_s if along > hi_s else along
    return np.array([min(max(a + along * b, x), y)
                     for a, b, x, y in zip(tp, kk, low, high, strict=True)])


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
