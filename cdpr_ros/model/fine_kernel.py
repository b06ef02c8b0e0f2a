"""The ``fine`` plant's velocity-Verlet sub-steps as a compiled kernel (numba).

The same arithmetic as :func:`cdpr_ros.model.dynamics.step_fine_numpy`, in the same order
(cable vector, its squared norm as ``(x*x + z*z) + y*y`` as numpy's ``einsum`` adds it, the
unit vector by division, the cable forces summed cable by cable, half-kick, drift, half-kick),
so the two agree bit for bit (``tests/test_fine_kernel.py``). numpy pays its per-operation
overhead ~40 times per sub-step; here one robot's sub-step is a few dozen flops in registers.
From :data:`PARALLEL_FROM` robots on, the robots are split over the cores (``prange``; each
robot is independent, so the split changes nothing), and with four cables the state goes in
columns so that each stage of a sub-step is one loop over robots that the compiler vectorises
(AVX: four robots at a time).

Compiled on first use (:func:`compile_for` does it ahead) and cached next to this file (or in
``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

#: From this many robots on, the robots are split over the cores.
PARALLEL_FROM = 256


def _sub_steps(p, v, t, anchors, g, inv_m, n_sub, h, i):  # type: ignore[no-untyped-def]
    """Robot ``i``: ``n_sub`` velocity-Verlet sub-steps of ``h`` seconds, in place."""
    n_cables = anchors.shape[0]
    half_h = 0.5 * h
    px, py, pz = p[i, 0], p[i, 1], p[i, 2]
    vx, vy, vz = v[i, 0], v[i, 1], v[i, 2]
    im = inv_m[i]
    ax = ay = az = 0.0
    for k in range(n_sub + 1):
        # a = g - inv_m * sum_c t_c * unit_c, with the cables summed in order
        sx = sy = sz = 0.0
        for c in range(n_cables):
            dx = px - anchors[c, 0]
            dy = py - anchors[c, 1]
            dz = pz - anchors[c, 2]
            norm = np.sqrt((dx * dx + dz * dz) + dy * dy)  # numpy einsum's order
            tc = t[i, c]
            sx += (dx / norm) * tc
            sy += (dy / norm) * tc
            sz += (dz / norm) * tc
        ax = g[0] - im * sx
        ay = g[1] - im * sy
        az = g[2] - im * sz
        if k > 0:  # the second half-kick of sub-step k
            vx += half_h * ax
            vy += half_h * ay
            vz += half_h * az
        if k == n_sub:
            break
        vx += half_h * ax
        vy += half_h * ay
        vz += half_h * az
        px += h * vx
        py += h * vy
        pz += h * vz
    p[i, 0], p[i, 1], p[i, 2] = px, py, pz
    v[i, 0], v[i, 1], v[i, 2] = vx, vy, vz


_robot = njit(cache=True, nogil=True, inline="always")(_sub_steps)


@njit(cache=True, nogil=True)
def _serial(p, v, t, anchors, g, inv_m, n_sub, h):  # type: ignore[no-untyped-def]
    for i in range(p.shape[0]):
        _robot(p, v, t, anchors, g, inv_m, n_sub, h, i)


@njit(cache=True, nogil=True, parallel=True)
def _parallel(p, v, t, anchors, g, inv_m, n_sub, h):  # type: ignore[no-untyped-def]
    for i in prange(p.shape[0]):
        _robot(p, v, t, anchors, g, inv_m, n_sub, h, i)


@njit(cache=True, nogil=True, inline="always")
def _acceleration4(px, py, pz, t, lo, m, a, g0, g1, g2, inv_m, ax, ay, az):  # type: ignore[no-untyped-def]
    """Four cables: the acceleration of robots ``lo:lo+m`` into ``ax, ay, az``, written out
    cable by cable so the loop over robots vectorises."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22, a30, a31, a32 = a
    for j in range(m):
        i = lo + j
        x, y, z = px[i], py[i], pz[i]
        dx, dy, dz = x - a00, y - a01, z - a02
        norm = np.sqrt((dx * dx + dz * dz) + dy * dy)
        tc = t[0, i]
        sx, sy, sz = (dx / norm) * tc, (dy / norm) * tc, (dz / norm) * tc
        dx, dy, dz = x - a10, y - a11, z - a12
        norm = np.sqrt((dx * dx + dz * dz) + dy * dy)
        tc = t[1, i]
        sx, sy, sz = sx + (dx / norm) * tc, sy + (dy / norm) * tc, sz + (dz / norm) * tc
        dx, dy, dz = x - a20, y - a21, z - a22
        norm = np.sqrt((dx * dx + dz * dz) + dy * dy)
        tc = t[2, i]
        sx, sy, sz = sx + (dx / norm) * tc, sy + (dy / norm) * tc, sz + (dz / norm) * tc
        dx, dy, dz = x - a30, y - a31, z - a32
        norm = np.sqrt((dx * dx + dz * dz) + dy * dy)
        tc = t[3, i]
        sx, sy, sz = sx + (dx / norm) * tc, sy + (dy / norm) * tc, sz + (dz / norm) * tc
        im = inv_m[i]
        ax[j] = g0 - im * sx
        ay[j] = g1 - im * sy
        az[j] = g2 - im * sz


@njit(cache=True, nogil=True, parallel=True)
def _parallel4(px, py, pz, vx, vy, vz, t, anchors, g, inv_m, n_sub, h, n_chunks):  # type: ignore[no-untyped-def]
    """Four cables, the state in columns and ``t`` (4, N): chunks of robots over the cores,
    each stage of a sub-step a loop over the chunk's robots."""
    n = px.shape[0]
    a = (anchors[0, 0], anchors[0, 1], anchors[0, 2], anchors[1, 0], anchors[1, 1],
         anchors[1, 2], anchors[2, 0], anchors[2, 1], anchors[2, 2], anchors[3, 0],
         anchors[3, 1], anchors[3, 2])
    g0, g1, g2 = g[0], g[1], g[2]
    half_h = 0.5 * h
    for c in prange(n_chunks):
        lo = c * n // n_chunks
        m = (c + 1) * n // n_chunks - lo
        ax, ay, az = np.empty(m), np.empty(m), np.empty(m)
        _acceleration4(px, py, pz, t, lo, m, a, g0, g1, g2, inv_m, ax, ay, az)
        for _ in range(n_sub):
            for j in range(m):
                i = lo + j
                vx[i] += half_h * ax[j]
                vy[i] += half_h * ay[j]
                vz[i] += half_h * az[j]
                px[i] += h * vx[i]
                py[i] += h * vy[i]
                pz[i] += h * vz[i]
            _acceleration4(px, py, pz, t, lo, m, a, g0, g1, g2, inv_m, ax, ay, az)
            for j in range(m):
                i = lo + j
                vx[i] += half_h * ax[j]
                vy[i] += half_h * ay[j]
                vz[i] += half_h * az[j]


def verlet_sub_steps(position: np.ndarray, velocity: np.ndarray, tensions: np.ndarray,
                     anchors: np.ndarray, gravity: np.ndarray, inv_mass: np.ndarray,
                     n_sub: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """New (position, velocity), each (N, 3) float64, after ``n_sub`` sub-steps of ``h`` s
    under ``tensions`` (N, n) held; ``inv_mass`` (N,) is each robot's 1 / m."""
    # writable copies: a read-only array (the robot description's) is another type to numba,
    # which would compile the kernel once more on the first real step
    anchors = np.array(anchors, dtype=np.float64, order="C")
    gravity = np.array(gravity, dtype=np.float64, order="C")
    inv_mass = np.array(inv_mass, dtype=np.float64, order="C")
    n_robots = len(position)
    if n_robots < PARALLEL_FROM or anchors.shape[0] != 4:
        p = np.array(position, dtype=np.float64, order="C")
        v = np.array(velocity, dtype=np.float64, order="C")
        kernel = _serial if n_robots < PARALLEL_FROM else _parallel
        kernel(p, v, np.ascontiguousarray(tensions, dtype=np.float64), anchors, gravity,
               inv_mass, int(n_sub), float(h))
        return p, v
    px, py, pz, vx, vy, vz = (np.array(a[:, k], dtype=np.float64)
                              for a in (position, velocity) for k in range(3))
    _parallel4(px, py, pz, vx, vy, vz,
               np.ascontiguousarray(np.asarray(tensions, dtype=np.float64).T), anchors,
               gravity, inv_mass, int(n_sub), float(h), 8 * numba.get_num_threads())
    return np.stack([px, py, pz], axis=1), np.stack([vx, vy, vz], axis=1)


def compile_for(n_robots: int, n_cables: int = 4) -> None:
    """Compile (or load from the cache) the kernel ``n_robots`` robots will use, now: a
    simulator calls it before its first state, so that the first step is not the one that
    waits for the compiler (about a second without a cache)."""
    n = min(n_robots, PARALLEL_FROM) if n_robots >= PARALLEL_FROM else 1
    anchors = np.eye(3)[np.arange(n_cables) % 3] * 3.0 + np.arange(n_cables)[:, None]
    verlet_sub_steps(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, n_cables)), anchors,
                     np.array([0.0, 0.0, -9.81]), np.ones(n), 1, 1e-3)
