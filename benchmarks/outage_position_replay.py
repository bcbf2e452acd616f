"""Open-loop hover replay with a 5 s GNSS gap at 70 s: position NEES in GPS flight and the gap.

ICM-42688-P white noise (1 kHz samples averaged per 10 ms period) and constant biases drawn
from the prior, GNSS position (0.3, 0.3, 0.5) m and velocity 0.1 m/s at 10 Hz, 20 seeds.
Run: ``PYTHONPATH=src python benchmarks/outage_position_replay.py [fused-ekf|fused-ukf]``.
"""

import sys

import numpy as np

from quadnav.navigation.fused import (
    GNSS_POS,
    GNSS_VEL,
    FusionParams,
    draw_replay_start,
    imu_sensor_noise,
    replay,
)
from quadnav.sensors.imu import icm42688p

kind = sys.argv[1] if len(sys.argv) > 1 else "fused-ekf"


def run(seed, DIV=10, dur=80.0):
    rng = np.random.default_rng(seed)
    c = icm42688p().consts()
    sn = imu_sensor_noise(c, True)
    params = FusionParams()
    n = int(dur * 100)
    x0, P0, ba, bg = draw_replay_start(params, sn, rng, [0.0, 0.0, 10.0])
    m = n * DIV
    f = np.zeros((m, 3))
    f[:, 2] = params.gravity_mps2
    f += ba + rng.standard_normal((m, 3)) * c.accel_white_std_mps2
    w = bg + rng.standard_normal((m, 3)) * c.gyro_white_std_radps
    fm = f.reshape(n, DIV, 3).mean(1)
    wm = w.reshape(n, DIV, 3).mean(1)
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    t = 0.01 * np.arange(1, n + 1)
    flags[(t >= 70) & (t < 75)] = 0
    ps, vs = np.array([0.3, 0.3, 0.5]), np.full(3, 0.1)
    gp = np.array([0, 0, 10.0]) + rng.standard_normal((n, 3)) * ps
    gv = rng.standard_normal((n, 3)) * vs
    r = replay(
        params,
        kind,
        x0,
        P0,
        fm,
        wm,
        flags,
        gp,
        np.tile(ps**2, (n, 1)),
        gv,
        np.tile(vs**2, (n, 1)),
        sensor=sn,
    )
    e = r.x[:, 0:3] - [0, 0, 10.0]
    return r.time_s, e, r.P[:, 0:3, 0:3]


runs = [run(s) for s in range(20)]
t = runs[0][0]
o = (t >= 70) & (t < 75)
g = (t > 20) & (t < 69.9)
E = np.array([r[1] for r in runs])
P = np.array([r[2] for r in runs])
nees = np.einsum("sni,snij,snj->sn", E, np.linalg.inv(P), E).mean(0)
print(kind, "pos NEES gps", nees[g].mean().round(2), "outage", nees[o].mean().round(2))
for j in range(3):
    print(
        "  axis",
        j,
        "e2/P gps",
        np.mean(E[:, g, j] ** 2 / P[:, g, j, j]).round(2),
        "outage",
        np.mean(E[:, o, j] ** 2 / P[:, o, j, j]).round(2),
    )
