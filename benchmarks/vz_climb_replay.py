"""Open-loop replay of a vertical climb: the fused filters' mean vertical-velocity error.

A synthetic flight (level attitude): hover 1 s, accelerate upward at 1 m/s^2 for 1 s, climb
at 1 m/s, decelerate at 10-11 s, hover. Exact IMU data (no white noise) with constant biases
drawn from the prior (ICM-42688-P figures), GNSS position (0.3, 0.3, 0.5) m and velocity 0.1 m/s
at 10 Hz, the filter at 100 Hz, prior errors of position, velocity and attitude drawn from the
prior. Prints, per filter kind, the mean over seeds of the vertical-velocity error and the
MC-average NEES (velocity, attitude) in windows.

Run: ``PYTHONPATH=src python benchmarks/vz_climb_replay.py [--seeds 40] [--duration 60]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from quadnav.navigation.consistency import chi2_bounds
from quadnav.navigation.fused import (
    GNSS_POS,
    GNSS_VEL,
    FusionParams,
    draw_replay_start,
    imu_sensor_noise,
    replay,
)
from quadnav.sensors.imu import icm42688p


def climb_truth(duration_s: float, rate_hz: float = 100.0):
    """Vertical acceleration, velocity and position at the end of each filter period."""
    n = int(round(duration_s * rate_hz))
    dt = 1.0 / rate_hz
    t0 = dt * np.arange(n)  # period starts
    a = np.where((t0 >= 1.0) & (t0 < 2.0), 1.0, 0.0) - np.where(
        (t0 >= 10.0) & (t0 < 11.0), 1.0, 0.0
    )
    v = np.cumsum(a) * dt
    vprev = v - a * dt
    z = 10.0 + np.cumsum(vprev * dt + 0.5 * a * dt * dt)
    return a, v, z


def climb_run(seed, kind="fused-ekf", duration_s=60.0, params=None, ba_std=None, gnss_scale=1.0):
    rng = np.random.default_rng(seed)
    c = icm42688p().consts()
    sn = imu_sensor_noise(c, gyro_turn_on_calibrated=True)
    if ba_std is not None:
        sn = sn._replace(initial_accel_bias_std_mps2=tuple(ba_std))
    params = params or FusionParams()
    g = params.gravity_mps2
    a, vz, z = climb_truth(duration_s, params.rate_hz)
    n = a.size
    x0, P0, ba, bg = draw_replay_start(params, sn, rng, [0.0, 0.0, 10.0])
    f = np.zeros((n, 3))
    f[:, 2] = g + a
    f += ba
    w = np.tile(bg, (n, 1))
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    ps, vs = np.array([0.3, 0.3, 0.5]) * gnss_scale, np.full(3, 0.1) * gnss_scale
    ptrue = np.zeros((n, 3))
    ptrue[:, 2] = z
    vtrue = np.zeros((n, 3))
    vtrue[:, 2] = vz
    gp = ptrue + rng.standard_normal((n, 3)) * ps
    gv = vtrue + rng.standard_normal((n, 3)) * vs
    r = replay(
        params, kind, x0, P0, f, w, flags, gp, np.tile(ps**2, (n, 1)), gv,
        np.tile(vs**2, (n, 1)), sensor=sn,
    )  # fmt: skip
    ev = r.x[:, 3:6] - vtrue
    ea = r.x[:, 6:9]
    nv = np.einsum("ni,nij,nj->n", ev, np.linalg.inv(r.P[:, 3:6, 3:6]), ev)
    na = np.einsum("ni,nij,nj->n", ea, np.linalg.inv(r.P[:, 6:9, 6:9]), ea)
    eb = r.x[:, 9:12] - ba
    return r.time_s, ev, nv, na, eb, np.sqrt(r.P[:, 5, 5])


WINDOWS = ((0.5, 3.0), (3.0, 11.0), (11.0, 30.0), (30.0, 60.0))


def summary(kind, seeds=40, duration_s=60.0, **kw):
    runs = [climb_run(s, kind, duration_s, **kw) for s in range(seeds)]
    t = runs[0][0]
    ev = np.array([r[1] for r in runs])
    nv = np.mean([r[2] for r in runs], axis=0)
    na = np.mean([r[3] for r in runs], axis=0)
    ebz = np.array([r[4][:, 2] for r in runs])
    sz = np.mean([r[5] for r in runs], axis=0)
    lo, hi = chi2_bounds(3, seeds)
    rows = []
    for t0, t1 in WINDOWS:
        m = (t > t0) & (t < min(t1, duration_s))
        per_seed = ev[:, m, 2].mean(axis=1)
        rows.append(
            (t0, t1, 1e3 * per_seed.mean(), 1e3 * per_seed.std(ddof=1) / np.sqrt(seeds),
             1e3 * sz[m].mean(), nv[m].mean(), na[m].mean(), 1e3 * ebz[:, m].mean())
        )  # fmt: skip
    return rows, (lo, hi)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--kinds", default="fused-ekf,fused-ukf")
    ap.add_argument("--ba-z", type=float, default=None, help="initial accel-bias sigma on z")
    args = ap.parse_args()
    kw = {}
    if args.ba_z is not None:
        c = icm42688p().consts()
        sn = imu_sensor_noise(c, True)
        b = list(sn.initial_accel_bias_std_mps2)
        b[2] = args.ba_z
        kw["ba_std"] = b
    for kind in args.kinds.split(","):
        rows, (lo, hi) = summary(kind, args.seeds, args.duration, **kw)
        print(f"{kind}: {args.seeds} seeds, NEES bounds (3 dof) [{lo:.2f}, {hi:.2f}]")
        print("  window      mean vz err [mm/s] (se)  sigma_vz  NEES vel  NEES att  ebz[mm/s2]")
        for t0, t1, m, se, s, nv, na, eb in rows:
            print(
                f"  {t0:4.1f}-{t1:4.1f}  {m:+7.2f} ({se:4.2f})          {s:6.2f}"
                f"   {nv:7.2f}  {na:7.2f}  {eb:+7.2f}"
            )


if __name__ == "__main__":
    main()
