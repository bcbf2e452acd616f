"""CPU time per estimator step: fused-ukf, fused-ekf and the ESKF against the paper's UKF.

Run with ``python benchmarks/bench_fusion.py``. Every figure is a compiled loop over
``--steps`` filter periods (as inside the simulation), compiled or loaded from Numba's cache
before anything is timed, and the best of ``--repeats`` runs: the machine may be shared, and the
minimum is the run least disturbed by other work.

Rows: prediction alone; prediction and a 6-measurement update every period (GNSS position and
velocity for the fused filters, position and attitude for the paper's UKF, as in
``bench_core.py``); and the rates of a flight, 100 Hz prediction with a 10 Hz GNSS update (the
paper's UKF also corrects with the gyroscope's attitude every period).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numba
import numpy as np

import quadnav
from quadnav.navigation.fused import (
    FUSED_EKF,
    FUSED_UKF,
    FusionParams,
    as_covariance,
    fused_predict,
    fused_update,
    initial_fused_state,
    make_fusion_workspace,
    make_monitor,
)
from quadnav.navigation.paper_ukf import (
    EstimatorParams,
    make_workspace,
    nav_ukf_predict,
    nav_ukf_update,
)
from quadnav.vehicle.dynamics import paper_table1, still_air

# Not cached on disk: Numba does not invalidate a cached caller when a callee in another file
# changes, and a stale loop compiled against an older workspace layout would crash.
jit = numba.njit(error_model="numpy")


@jit
def _fused_steps(kind, x, P, mon, f, w, dt, gp, pv, gv, vv, every, fc, ws):
    for k in range(f.shape[0]):
        fused_predict(kind, x, P, mon, f[k], w[k], dt, fc, ws)
        if every > 0 and (k + 1) % every == 0:
            fused_update(kind, x, P, mon, gp[k], pv[k], True, gv[k], vv[k], True, fc, ws)


@jit
def _paper_steps(x, P, u, dt, pos, att, pos_every, use_att, vp, aero, uc, ws):
    for k in range(pos.shape[0]):
        nav_ukf_predict(x, P, u, 0.0, dt, vp, aero, uc, ws)
        use_pos = pos_every > 0 and (k + 1) % pos_every == 0
        nav_ukf_update(x, P, pos[k], use_pos, uc.r_pos_gps, att[k], use_att, uc.r_att, uc, ws)


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def hover_inputs(n: int, seed: int = 0) -> dict:
    """A noisy hover at 10 m: IMU means, GNSS fixes and attitude readings (seeded)."""
    rng = np.random.default_rng(seed)
    g = paper_table1().gravity_mps2
    return {
        "f": np.array([0.0, 0.0, g]) + rng.normal(0.0, 0.05, (n, 3)),
        "w": rng.normal(0.0, 0.02, (n, 3)),
        "gp": np.array([0.0, 0.0, 10.0]) + rng.normal(0.0, 0.3, (n, 3)),
        "pv": as_covariance(np.tile([0.09, 0.09, 0.25], (n, 1)), n),
        "gv": rng.normal(0.0, 0.1, (n, 3)),
        "vv": as_covariance(np.full((n, 3), 0.01), n),
        "att": rng.normal(0.0, 0.01, (n, 3)),
    }


def bench_fused(kind: int, every: int, data: dict, repeats: int) -> float:
    """Microseconds per filter period; ``every`` = periods per GNSS update (0: none)."""
    params = FusionParams()  # tuning only; the kind is the int code passed to the loop
    fc, ws = params.consts(), make_fusion_workspace()
    x0 = initial_fused_state(np.array([0.0, 0.0, 10.0]), np.zeros(3), np.zeros(3))
    P0 = params.initial_covariance()
    n = data["f"].shape[0]

    def run():
        _fused_steps(
            kind,
            x0.copy(),
            P0.copy(),
            make_monitor(),
            data["f"],
            data["w"],
            params.dt_s,
            data["gp"],
            data["pv"],
            data["gv"],
            data["vv"],
            every,
            fc,
            ws,
        )

    run()
    return best_of(run, repeats) / n * 1e6


def bench_paper(pos_every: int, use_att: bool, data: dict, repeats: int) -> float:
    """The same for the paper's UKF (its 6-DOF process model driven by the commanded inputs)."""
    vehicle, est = paper_table1(), EstimatorParams()
    vp, uc, ws = vehicle.consts(), est.consts(), make_workspace()
    x0 = np.zeros(12)
    x0[2] = 10.0
    P0 = est.initial_covariance()
    u = np.array([vehicle.mass_kg * vehicle.gravity_mps2, 0.0, 0.0, 0.0])
    n = data["f"].shape[0]
    dt = 1.0 / est.rate_hz
    aero = still_air()

    def run():
        _paper_steps(
            x0.copy(),
            P0.copy(),
            u,
            dt,
            data["gp"],
            data["att"],
            pos_every,
            use_att,
            vp,
            aero,
            uc,
            ws,
        )

    run()
    return best_of(run, repeats) / n * 1e6


def bench_interfaced(name: str, every: int, data: dict, repeats: int) -> float:
    """The same for an estimator on the estimators' interface (the built-in ESKF), its inputs
    in the interface's layout (quadnav.navigation.registry), its start the urban scenario's."""
    from quadnav.analysis.compare import _own_loop
    from quadnav.navigation import registry as r
    from quadnav.sim.loop import own_estimator_start

    est = r.get_estimator(name)
    sc = quadnav.load_scenario("urban-delivery", {"estimator.strategy": name})
    x0 = np.zeros(12)
    x0[2] = 10.0
    consts, x, P = own_estimator_start(sc, est, x0)
    n = data["f"].shape[0]
    imu = np.zeros((n, r.IMU_WIDTH))
    imu[:, r.I_FORCE : r.I_FORCE + 3] = data["f"]
    imu[:, r.I_RATE : r.I_RATE + 3] = data["w"]
    imu[:, r.I_SAMPLES] = 10
    gnss = np.zeros((n, r.GNSS_WIDTH))
    if every > 0:
        gnss[every - 1 :: every, r.G_NEW] = 1.0
    gnss[:, r.G_POS : r.G_POS + 3] = data["gp"]
    gnss[:, r.G_POS_COV : r.G_POS_COV + 9] = data["pv"].reshape(n, 9)
    gnss[:, r.G_VEL : r.G_VEL + 3] = data["gv"]
    gnss[:, r.G_VEL_COV : r.G_VEL_COV + 9] = data["vv"].reshape(n, 9)
    nav, cov = np.zeros(12), np.zeros((12, 12))
    dt = 1.0 / sc.fusion.rate_hz

    def run():
        _own_loop(est.step, dt, imu, gnss, consts, x.copy(), P.copy(), nav, cov)

    run()
    return best_of(run, repeats) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    data = hover_inputs(args.steps)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, quadnav {quadnav.__version__}; "
        f"best of {args.repeats} repeats of {args.steps} steps (the machine may be shared)"
    )
    rows = [
        (
            "fused-ukf (15 states, 31 sigma points)",
            bench_fused(FUSED_UKF, 0, data, args.repeats),
            bench_fused(FUSED_UKF, 1, data, args.repeats),
            bench_fused(FUSED_UKF, 10, data, args.repeats),
        ),
        (
            "fused-ekf (15 states, analytic Jacobian)",
            bench_fused(FUSED_EKF, 0, data, args.repeats),
            bench_fused(FUSED_EKF, 1, data, args.repeats),
            bench_fused(FUSED_EKF, 10, data, args.repeats),
        ),
        (
            "eskf (15 error states, the interface)",
            bench_interfaced("eskf", 0, data, args.repeats),
            bench_interfaced("eskf", 1, data, args.repeats),
            bench_interfaced("eskf", 10, data, args.repeats),
        ),
        (
            "paper UKF (12 states, 25 sigma points)",
            bench_paper(0, False, data, args.repeats),
            bench_paper(1, True, data, args.repeats),
            bench_paper(10, True, data, args.repeats),
        ),
    ]
    head = ("estimator", "predict", "predict+update(6)", "100 Hz + 10 Hz GNSS")
    print(f"{head[0]:<46}{head[1]:>10}{head[2]:>20}{head[3]:>22}   [us per period]")
    for name, a, b, c in rows:
        print(f"{name:<46}{a:>10.2f}{b:>20.2f}{c:>22.2f}")


if __name__ == "__main__":
    main()
