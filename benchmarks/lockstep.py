"""Lockstep prototype (issue 25, item 3): many runs advanced together, the runs the innermost,
SIMD-friendly dimension of the arithmetic, against the same runs one after another.

Usage::

    PYTHONPATH=src python benchmarks/lockstep.py [--runs 1 4 16 64 256] [--repeats 7]

The piece measured is the one that dominates a flight: the paper UKF's prediction
(:func:`quadnav.navigation.paper_ukf.nav_ukf_predict`: 25 sigma points from a Cholesky factor
of the 12 x 12 covariance, each advanced by the process model's midpoint step, eqs. 15 and 21,
then their weighted mean and covariance), with ``fig9-multimode``'s filter constants, at 100 Hz.

* **one after another**: quadnav's own compiled ``nav_ukf_predict``, called for each run;
* **lockstep, libm**: the same arithmetic, in the same order, on arrays whose last axis is the
  run, every loop innermost over the runs; sine and cosine from the C library, one call per
  run (Numba's LLVM here has no vector maths library: ``numba -s`` says SVML is not
  operational). Its result is checked against the scalar one to rounding (1e-12 relative:
  the filter lets LLVM reassociate its sums over sigma points, ``quadnav._jit.jit_reduce``);
* **lockstep, polynomial**: as above, but sine and cosine from a polynomial that LLVM can
  vectorise (Cody-Waite reduction by pi/2 and fdlibm's minimax kernels, Sun Microsystems
  1993), whose values differ from the C library's in the last bits: checked the same way.

The gain per core is the time of the scalar calls over the lockstep time for the same runs;
the issue keeps lockstep if it gains at least 2x per core.
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from quadnav.frames import N_STATE
from quadnav.navigation.paper_ukf import make_workspace, nav_ukf_predict
from quadnav.sim.loop import paper_ukf_sensor_noise
from quadnav.sim.scenarios import load_scenario
from quadnav.vehicle.dynamics import still_air

njit = numba.njit(cache=False, error_model="numpy", nogil=True)

TWO_PI = 2.0 * math.pi
# Cody-Waite split of pi/2 and fdlibm's kernel coefficients (k_sin.c, k_cos.c, e_rem_pio2.c).
_PIO2_HI = 1.57079632673412561417e00
_PIO2_LO = 6.07710050650619224932e-11
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
S1, S2, S3, S4, S5, S6 = _S
C1, C2, C3, C4, C5, C6 = _C


@njit
def _sincos_poly(x: float) -> tuple[float, float]:
    """sin(x), cos(x) without a branch (so a loop of them vectorises): reduce by the nearest
    multiple k of pi/2, evaluate both kernels, pick and negate by k mod 4 with selects."""
    k = math.floor(x * (2.0 / math.pi) + 0.5)
    y = (x - k * _PIO2_HI) - k * _PIO2_LO
    z = y * y
    s = y + y * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    c = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    q = k - 4.0 * math.floor(0.25 * k)  # k mod 4, kept a double: selects on it vectorise
    odd = (q == 1.0) | (q == 3.0)
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if q >= 2.0 else sin_x
    cos_x = -cos_x if (q == 1.0) | (q == 2.0) else cos_x
    return sin_x, cos_x


@njit
def _sincos_libm(x: float) -> tuple[float, float]:
    return np.sin(x), np.cos(x)


def _make_lockstep(poly: bool):
    sincos = _sincos_poly if poly else _sincos_libm

    @njit
    def derivative(S, p, U, rotor, vp, K, sph, cph, sth, cth, sps, cps):
        """``state_derivative`` (still air: the filter's model) of point ``p`` of every run."""
        N = S.shape[2]
        for r in range(N):
            sph[r], cph[r] = sincos(S[p, 3, r])
            sth[r], cth[r] = sincos(S[p, 4, r])
            sps[r], cps[r] = sincos(S[p, 5, r])
        for r in range(N):
            a = U[0, r] / vp.mass_kg
            K[0, r] = S[p, 6, r]
            K[1, r] = S[p, 7, r]
            K[2, r] = S[p, 8, r]
            pd, td, sd = S[p, 9, r], S[p, 10, r], S[p, 11, r]
            K[3, r] = pd
            K[4, r] = td
            K[5, r] = sd
            K[6, r] = (cph[r] * sth[r] * cps[r] + sph[r] * sps[r]) * a
            K[7, r] = (cph[r] * sth[r] * sps[r] - sph[r] * cps[r]) * a
            K[8, r] = -vp.gravity_mps2 + cph[r] * cth[r] * a
            K[9, r] = (
                td * sd * (vp.iyy - vp.izz) / vp.ixx
                + vp.rotor_inertia / vp.ixx * td * rotor[r]
                + U[1, r] / vp.ixx
            )
            K[10, r] = (
                pd * sd * (vp.izz - vp.ixx) / vp.iyy
                - vp.rotor_inertia / vp.iyy * pd * rotor[r]
                + U[2, r] / vp.iyy
            )
            K[11, r] = pd * td * (vp.ixx - vp.iyy) / vp.izz + U[3, r] / vp.izz

    @njit
    def predict(X, P, U, rotor, dt, vp, lam, wm, wc, q, mask, W):
        """``nav_ukf_predict`` of every run: ``X`` (12, N), ``P`` (12, 12, N); ``W`` work."""
        L, CHI, K1, K2, TMP, DEV, s, inv, trig = W
        n, N = X.shape
        sph, cph, sth, cth, sps, cps = trig
        # Cholesky factor of each P (as cholesky_lower), runs innermost
        for j in range(n):
            for r in range(N):
                s[r] = P[j, j, r]
            for k in range(j):
                for r in range(N):
                    s[r] -= L[j, k, r] * L[j, k, r]
            for r in range(N):
                d = math.sqrt(s[r])
                L[j, j, r] = d
                inv[r] = 1.0 / d
            for i in range(j + 1, n):
                for r in range(N):
                    s[r] = P[i, j, r]
                for k in range(j):
                    for r in range(N):
                        s[r] -= L[i, k, r] * L[j, k, r]
                for r in range(N):
                    L[i, j, r] = s[r] * inv[r]
            for i in range(j):
                for r in range(N):
                    L[i, j, r] = 0.0
        # sigma points
        c = math.sqrt(n + lam)
        for j in range(n):
            for r in range(N):
                CHI[0, j, r] = X[j, r]
        for i in range(n):
            for j in range(n):
                for r in range(N):
                    d = c * L[j, i, r]
                    CHI[1 + i, j, r] = X[j, r] + d
                    CHI[1 + n + i, j, r] = X[j, r] - d
        # each point advanced by the midpoint rule
        npts = CHI.shape[0]
        h = 0.5 * dt
        for p in range(npts):
            derivative(CHI, p, U, rotor, vp, K1, sph, cph, sth, cth, sps, cps)
            for j in range(n):
                for r in range(N):
                    TMP[0, j, r] = CHI[p, j, r] + h * K1[j, r]
            derivative(TMP, 0, U, rotor, vp, K2, sph, cph, sth, cth, sps, cps)
            for j in range(n):
                for r in range(N):
                    CHI[p, j, r] = CHI[p, j, r] + dt * K2[j, r]
        # weighted mean (angles as wrapped offsets from the first point) and covariance
        for j in range(n):
            for r in range(N):
                X[j, r] = 0.0
        for p in range(npts):
            w = wm[p]
            for j in range(n):
                if mask[j]:
                    for r in range(N):
                        X[j, r] += w * _wrap(CHI[p, j, r] - CHI[0, j, r])
                else:
                    for r in range(N):
                        X[j, r] += w * CHI[p, j, r]
        for j in range(n):
            if mask[j]:
                for r in range(N):
                    X[j, r] = _wrap(CHI[0, j, r] + X[j, r])
        for p in range(npts):
            for j in range(n):
                for r in range(N):
                    d = CHI[p, j, r] - X[j, r]
                    DEV[p, j, r] = _wrap(d) if mask[j] else d
        for a in range(n):
            for b in range(a, n):
                for r in range(N):
                    s[r] = 0.0
                for p in range(npts):
                    w = wc[p]
                    for r in range(N):
                        s[r] += (w * DEV[p, a, r]) * DEV[p, b, r]
                for r in range(N):
                    P[a, b, r] = s[r]
                    P[b, a, r] = s[r]
            for r in range(N):
                P[a, a, r] += q[a]

    @njit
    def steps(X, P, P0, U, rotor, dt, vp, lam, wm, wc, q, mask, W, n_steps):
        for _ in range(n_steps):
            predict(X, P, U, rotor, dt, vp, lam, wm, wc, q, mask, W)
            P[:] = P0

    return predict, steps


@njit
def _wrap(a: float) -> float:
    """``quadnav.frames.wrap_angle``, branch-free: ``a - 2 pi floor(...)`` is ``a`` exactly
    when ``a`` is in range (the floor is 0), so the same numbers."""
    return a - TWO_PI * math.floor((a + math.pi) * (0.5 / math.pi))


@njit
def _scalar(X, P, P0, U, rotor, dt, vp, aero, uc, ws, n_steps):
    """``n_steps`` predictions of each run, one run after another, each from ``P0`` again (the
    covariance would otherwise grow from step to step)."""
    for _ in range(n_steps):
        for r in range(X.shape[0]):
            nav_ukf_predict(X[r], P[r], U[r], rotor[r], dt, vp, aero, uc, ws)
        P[:] = P0


def _work(N: int, npts: int):
    n = N_STATE
    return (
        np.zeros((n, n, N)), np.zeros((npts, n, N)), np.zeros((n, N)), np.zeros((n, N)),
        np.zeros((1, n, N)), np.zeros((npts, n, N)), np.zeros(N), np.zeros(N),
        tuple(np.zeros(N) for _ in range(6)),
    )  # fmt: skip


def _inputs(N: int, rng: np.random.Generator, vp):
    """N runs' estimates near a hover, each its own covariance and inputs."""
    X = np.zeros((N, N_STATE))
    X[:, 0:3] = rng.normal(0.0, 5.0, (N, 3))
    X[:, 3:5] = rng.normal(0.0, 0.05, (N, 2))
    X[:, 5] = rng.uniform(-3.0, 3.0, N)
    X[:, 6:9] = rng.normal(0.0, 0.5, (N, 3))
    X[:, 9:12] = rng.normal(0.0, 0.05, (N, 3))
    P = np.empty((N, N_STATE, N_STATE))
    for r in range(N):
        A = rng.normal(0.0, 0.05, (N_STATE, N_STATE))
        P[r] = A @ A.T + np.diag(rng.uniform(0.01, 0.2, N_STATE))
    U = np.zeros((N, 4))
    U[:, 0] = vp.mass_kg * vp.gravity_mps2 * rng.uniform(0.9, 1.1, N)
    U[:, 1:4] = rng.normal(0.0, 0.01, (N, 3))
    return X, P, U, rng.normal(0.0, 50.0, N)


def measure(N: int, repeats: int, steps: int) -> dict:
    """CPU time [us] per run and prediction of each way, for ``N`` runs (best of
    ``repeats`` timings of ``steps`` predictions each), after checking each way's numbers."""
    sc = load_scenario("fig9-multimode")
    uc = sc.estimator.consts(paper_ukf_sensor_noise(sc))
    vp, aero = sc.vehicle.consts(), still_air(sc.drag)
    dt = 1.0 / sc.estimator.rate_hz
    X, P, U, rotor = _inputs(N, np.random.default_rng(N), vp)
    ws = make_workspace()
    lam, wm, wc = float(uc["lam"]), uc["wm"].copy(), uc["wc"].copy()
    q = uc["q_diag"] * dt
    mask = uc["angle_mask"].view(np.bool_).copy()
    XL, PL = np.ascontiguousarray(X.T), np.ascontiguousarray(P.transpose(1, 2, 0))
    UL = np.ascontiguousarray(U.T)

    _scalar(X.copy(), P.copy(), P, U, rotor, dt, vp, aero, uc, ws, 1)  # compiled here
    # one prediction each way from the same start: the numbers first
    xs, ps = X.copy(), P.copy()
    for r in range(N):
        nav_ukf_predict_once(xs[r], ps[r], U[r], rotor[r], dt, vp, aero, uc, ws)
    out = {"runs": N}
    for name, poly in (("libm", False), ("poly", True)):
        one, fn = _make_lockstep(poly)
        w = _work(N, wm.shape[0])
        xl, pl = XL.copy(), PL.copy()
        one(xl, pl, UL, rotor, dt, vp, lam, wm, wc, q, mask, w)
        # rounding apart: the filter's sums over sigma points may be reassociated by LLVM
        # (quadnav._jit.jit_reduce), the lockstep ones are not; and the polynomial's last bits
        np.testing.assert_allclose(xl.T, xs, rtol=1e-12, atol=1e-13, err_msg=name)
        np.testing.assert_allclose(pl.transpose(2, 0, 1), ps, rtol=1e-10, atol=1e-14, err_msg=name)

        def timed(fn=fn, w=w):
            xl, pl = XL.copy(), PL.copy()
            t0 = time.process_time()
            fn(xl, pl, PL, UL, rotor, dt, vp, lam, wm, wc, q, mask, w, steps)
            return time.process_time() - t0

        out[name] = min(timed() for _ in range(repeats)) / (steps * N) * 1e6

    def scalar():
        xs, ps = X.copy(), P.copy()
        t0 = time.process_time()
        _scalar(xs, ps, P, U, rotor, dt, vp, aero, uc, ws, steps)
        return time.process_time() - t0

    out["scalar"] = min(scalar() for _ in range(repeats)) / (steps * N) * 1e6
    return out


@njit
def nav_ukf_predict_once(x, P, u, rotor, dt, vp, aero, uc, ws):
    nav_ukf_predict(x, P, u, rotor, dt, vp, aero, uc, ws)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 4, 16, 64, 256, 1024])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--work", type=int, default=20_000, help="run-steps per timing")
    args = ap.parse_args()
    print("paper UKF prediction (fig9-multimode's filter), CPU time per run and step [us]")
    print("| runs | one after another | lockstep, libm | gain | lockstep, polynomial | gain |")
    print("|---:|---:|---:|---:|---:|---:|")
    for N in args.runs:
        m = measure(N, args.repeats, max(1, args.work // N))
        print(
            f"| {N} | {m['scalar']:.2f} | {m['libm']:.2f} | {m['scalar'] / m['libm']:.2f} x "
            f"| {m['poly']:.2f} | {m['scalar'] / m['poly']:.2f} x |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
