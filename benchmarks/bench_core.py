"""Wall time of the hot loop: one 220 s scenario, and one UKF predict+update step.

Run with ``python benchmarks/bench_core.py``. Compilation is done (or loaded from Numba's
cache) before anything is timed; each figure is the best of several repeats, which is the
least disturbed by other work on the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import quadnav
from quadnav._jit import jit
from quadnav.navigation.fused import make_fusion_workspace
from quadnav.navigation.paper_ukf import make_workspace, nav_ukf_predict, nav_ukf_update
from quadnav.sim.loop import CLOCK_TICK, make_buffers, make_clock, prepare, run_prepared
from quadnav.vehicle.dynamics import still_air


@jit
def _ukf_steps(x, P, u, dt, pos, att, vp, aero, uc, ws):
    for i in range(pos.shape[0]):
        nav_ukf_predict(x, P, u, 0.0, dt, vp, aero, uc, ws)
        nav_ukf_update(x, P, pos[i], True, uc.r_pos_gps[:], att[i], True, uc.r_att[:], uc, ws)


def best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_scenario(name: str, repeats: int, overrides: dict | None = None) -> dict:
    """Best-of times of ``simulate`` and of the kernel alone on seed 1; the cost per physics
    step divides by the steps the run flew (a run that ends early, in a collision, flies fewer
    than it scheduled, and two versions that end it at different times would not compare)."""
    sc = quadnav.load_scenario(name, overrides or {})
    quadnav.simulate(sc, seed=0)  # warm-up: compile or load the cache
    total = best_of(lambda: quadnav.simulate(sc, seed=1), repeats)
    ws = make_workspace()
    fws = make_fusion_workspace()
    pr = prepare(sc, 1)

    clock = make_clock()

    def kernel_only():
        clock[:] = 0
        run_prepared(pr, make_buffers(pr.n_log), ws, fws, clock)

    kernel = best_of(kernel_only, repeats)
    ticks = int(clock[CLOCK_TICK])
    return {
        "scenario": name,
        "simulate_s": total,
        "kernel_s": kernel,
        "physics_steps": ticks,
        "scheduled_steps": pr.rc.n_ticks,
        "us_per_physics_step": kernel / ticks * 1e6,
    }


def bench_ukf(n_steps: int, repeats: int) -> float:
    sc = quadnav.load_scenario("fig9-multimode")
    vp, uc = sc.vehicle.consts(), sc.estimator.consts()
    ws = make_workspace()
    x0 = np.zeros(12)
    x0[2] = 10.0
    P0 = sc.estimator.initial_covariance()
    u = np.array([sc.vehicle.mass_kg * sc.vehicle.gravity_mps2, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    pos = x0[:3] + rng.normal(0, 0.3, (n_steps, 3))
    att = rng.normal(0, 0.01, (n_steps, 3))
    dt = 1.0 / sc.estimator.rate_hz

    def run():
        _ukf_steps(x0.copy(), P0.copy(), u, dt, pos, att, vp, still_air(), uc, ws)

    run()
    return best_of(run, repeats) / n_steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scenario", default="fig9-multimode", help="built-in scenario to time")
    ap.add_argument("--strategy", help="estimator.strategy override (default: the scenario's)")
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, quadnav {quadnav.__version__}"
    )
    over = {"estimator.strategy": args.strategy} if args.strategy else {}
    r = bench_scenario(args.scenario, args.repeats, over)
    label = args.scenario + (f" ({args.strategy})" if args.strategy else "")
    flown = r["physics_steps"]
    ended = "" if flown >= r["scheduled_steps"] else f" of {r['scheduled_steps']}, ended early"
    print(
        f"{label} ({flown} RK4 steps{ended}): "
        f"simulate() {r['simulate_s']:.3f} s, "
        f"kernel {r['kernel_s']:.3f} s ({r['us_per_physics_step']:.2f} us per physics step, "
        "sensing, estimation and control included)"
    )
    us = bench_ukf(2000, args.repeats)
    print(
        f"UKF predict+update (12 states, 25 sigma points, 6 measurements): {us:.2f} us per step "
        "(compiled loop, as inside the simulation)"
    )


if __name__ == "__main__":
    main()
