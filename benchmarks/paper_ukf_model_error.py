"""How wrong the paper UKF's GPS-mode process model is, flown from the true state: the measured
figures behind ``paper_ukf.PROCESS_NOISE_VEL_UP`` (docs/consistency.md, "The paper UKF's
vertical channel").

    python benchmarks/paper_ukf_model_error.py [--scenario fig7-gps] [--seeds 100]

For every filter period ``T`` of GPS flight (take-off to the last second) the model
(:func:`~quadnav.navigation.paper_ukf.propagate_points`: the estimator's integrator and
substeps, the airframe's drag in still air, the inputs the motors were given averaged over the
period, as the loop hands them to the filter) is started at the true state ``x_k`` and
compared with the true state one period later:

    w_k = x(t_k + T) - f(x(t_k), mean u over [t_k, t_k + T), T)

The table gives, per state component, ``sqrt(mean(w^2) / T)``: the white-noise density
[unit/sqrt(s)] a process noise would need to describe that error (compare the filter's q:
0.001 m, 0.001 rad, 0.002 / 1e-4 m/s, 0.02 rad/s per sqrt(s)). The run is logged at the
physics rate, so the log's inputs are the ones each tick applied. About 2.5 s per 220 s
flight, after the compile.
"""

from __future__ import annotations

import argparse

import numpy as np

import quadnav
from quadnav.navigation.paper_ukf import propagate_points
from quadnav.vehicle.dynamics import still_air

LABELS = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "p", "q", "r")


def one_step_errors(r: quadnav.SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """``(t, w)``: the start time [s] of each filter period and the model's one-step error
    ``w`` (periods, 12) from the true state (yaw wrapped), of a run logged every tick."""
    sc = r.scenario
    est = sc.estimator
    div = round(sc.physics.rate_hz / est.rate_hz)
    period = 1.0 / est.rate_hz
    vc, air = sc.vehicle.consts(), still_air(sc.drag)
    midpoint = est.integrator == "midpoint"
    om = r.motor_speeds
    rotor = -om[:, 0] + om[:, 1] - om[:, 2] + om[:, 3]  # mixer.rotor_sum, per tick
    n = (r.state.shape[0] - 1) // div
    out, scratch = np.zeros(12), np.zeros((5, 12))
    w = np.empty((n, 12))
    for i in range(n):
        k = i * div
        row = r.state[k : k + 1].copy()
        u = r.inputs[k : k + div].mean(axis=0)
        propagate_points(
            row, u, rotor[k : k + div].mean(), vc, air, period, est.substeps, midpoint, out, scratch
        )
        w[i] = r.state[k + div] - row[0]
    w[:, 5] = (w[:, 5] + np.pi) % (2.0 * np.pi) - np.pi
    return r.time[: n * div : div], w


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="fig7-gps")
    p.add_argument("--seeds", default="100", help="comma-separated seeds")
    args = p.parse_args(argv)
    sc = quadnav.load_scenario(args.scenario)
    sc = sc.with_overrides({"log.rate_hz": sc.physics.rate_hz})  # the inputs of every tick
    period = 1.0 / sc.estimator.rate_hz
    ws = []
    for seed in (int(s) for s in args.seeds.split(",")):
        t, w = one_step_errors(quadnav.simulate(sc, seed=seed))
        gps = (t > sc.trajectory.takeoff_end_s) & (t < sc.physics.duration_s - 1.0)
        ws.append(w[gps])
    w = np.concatenate(ws)
    print(f"{args.scenario}, seeds {args.seeds}: {w.shape[0]} filter periods of {period:g} s")
    print("| state | sqrt(mean w^2 / T) [unit/sqrt(s)] |\n|---|---|")
    for j, name in enumerate(LABELS):
        print(f"| {name} | {np.sqrt(np.mean(w[:, j] ** 2) / period):.2e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
