"""Attitude consistency of the fused filters at hover: a replay with a known truth.

At hover a body-x accelerometer bias b_x and a pitch error are indistinguishable (the nonlinear
set of states consistent with the data is the curve ``b(eta) = f - R(eta)^T g``), so no filter
should learn the tilt beyond its prior combination with the bias. An EKF on Euler angles and
body-frame biases, linearised at its own estimate, does: the coupling of the horizontal bias
into the very precisely observed vertical channel, ``dv_z/db_x = sin(theta_hat)``, turns with
every correction of the tilt estimate, and the filter gains information along a direction that
is unobservable (the EKF observability mismatch of Huang, Mourikis and Roumeliotis, IJRR 2010;
Hesch et al., IEEE T-RO 2014). Linearised at the truth, the same filter was consistent on this
data (NEES 3.76 / 3.77 / 3.83 in the three windows below; docs/consistency.md).

The filters now keep their error on the group (right-invariant attitude and velocity errors,
biases' errors in the world frame, carried over at every correction): the tilt/bias direction
is then ``zeta_a = [g]x xi``, the same at every estimate, and no information leaks into it.
These tests fly both kinds through the same 20 seeded hovers of 200 s.
"""

import numpy as np
import pytest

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

#: A 20-seed, 200 s replay of both filters: about 15 s.
pytestmark = pytest.mark.slow

SEEDS = 20
DURATION_S = 200.0
DIV = 10  # IMU samples (1 kHz) per filter period (100 Hz)


def hover_nees(seed: int, kind: str = "fused-ekf"):
    """Attitude NEES per filter period of one hover replay with a drawn prior error."""
    rng = np.random.default_rng(seed)
    c = icm42688p().consts()
    sn = imu_sensor_noise(c, gyro_turn_on_calibrated=True)
    params = FusionParams()
    n = int(DURATION_S * 100)
    x_true = np.zeros(15)
    x_true[2] = 10.0
    # the filter's prior error is as it believes
    x0, P0, ba, bg = draw_replay_start(params, sn, rng, x_true[0:3])
    # Hover at rest, attitude zero: the IMU reads gravity, its biases and white noise.
    m = n * DIV
    f = np.zeros((m, 3))
    f[:, 2] = params.gravity_mps2
    f += ba + rng.standard_normal((m, 3)) * c.accel_white_std_mps2
    w = bg + rng.standard_normal((m, 3)) * c.gyro_white_std_radps
    f_mean = f.reshape(n, DIV, 3).mean(axis=1)
    w_mean = w.reshape(n, DIV, 3).mean(axis=1)
    flags = np.zeros(n, dtype=np.int64)
    flags[9::10] = GNSS_POS | GNSS_VEL
    ps, vs = np.array([0.3, 0.3, 0.5]), np.full(3, 0.1)
    gp = x_true[0:3] + rng.standard_normal((n, 3)) * ps
    gv = rng.standard_normal((n, 3)) * vs
    r = replay(
        params, kind, x0, P0, f_mean, w_mean, flags, gp, np.tile(ps**2, (n, 1)), gv,
        np.tile(vs**2, (n, 1)), sensor=sn,
    )  # fmt: skip
    e = r.x[:, 6:9]
    return r.time_s, np.einsum("ni,nij,nj->n", e, np.linalg.inv(r.P[:, 6:9, 6:9]), e)


KINDS = ("fused-ekf", "fused-ukf")


@pytest.fixture(scope="module", params=KINDS)
def mc_nees(request):
    runs = [hover_nees(s, request.param) for s in range(SEEDS)]
    return runs[0][0], np.mean([r[1] for r in runs], axis=0)


def _window(mc_nees, t0, t1):
    t, nees = mc_nees
    return nees[(t > t0) & (t < t1)].mean()


def test_hover_attitude_nees_consistent_early(mc_nees):
    """Over 5-20 s the MC-average attitude NEES lies in the chi^2 bounds for 20 runs."""
    lo, hi = chi2_bounds(3, SEEDS)
    assert lo <= _window(mc_nees, 5.0, 20.0) <= hi


def test_hover_attitude_nees_consistent_late(mc_nees):
    """Over 70-200 s as well: no spurious tilt information accumulates (the Euler EKF reached
    19.4 here, its UKF 55.8)."""
    lo, hi = chi2_bounds(3, SEEDS)
    assert lo <= _window(mc_nees, 20.0, 70.0) <= hi
    assert lo <= _window(mc_nees, 70.0, DURATION_S) <= hi
