"""A touch-down is sensed: the IMU integrates the ground's impulse (docs/consistency.md,
``threat-jamming``).

The ground stops and levels a vehicle that lands (``quadnav.sim.stages.integrate``); an
accelerometer and a gyro sense that impulse like any other force and rotation
(``contact_impulse``, ``sense_contact``). Before they did, the filters saw the vehicle stop
without a force that stopped it: after the ``"descend"`` failsafe's touch-down on
``threat-jamming`` their vertical velocity kept the 0.5 m/s descent rate against a 0.03 m/s
standard deviation (15 sigma), and the controller, holding what it took for a vehicle at
rest, climbed away at that rate (5-7 m in the 12-15 s to the end of these flights).
"""

import numpy as np
import pytest

import quadnav

#: threat-jamming seeds whose failsafe descent touches down (at 79.9 s and 83.5 s), outside
#: the benchmark's 100-119; the flights end before the fix comes back.
SEEDS = (0, 3)
DURATION_S = 95.0


@pytest.mark.parametrize("kind", ["fused-ekf", "fused-ukf"])
@pytest.mark.parametrize("seed", SEEDS)
def test_after_a_touch_down_the_vehicle_stays_down_and_its_vertical_velocity_is_consistent(
    kind, seed
):
    sc = quadnav.load_scenario(
        "threat-jamming", {"estimator.strategy": kind, "physics.duration_s": DURATION_S}
    )
    r = quadnav.simulate(sc, seed=seed)
    assert r.completed
    z = r.state[:, 2]
    up = int(np.argmax(z > 0.5))  # took off
    on = np.flatnonzero(z[up:] <= 0.0)
    assert on.size, "the failsafe's descent no longer touches down: pick another seed"
    t_down = r.time[up + on[0]]
    assert r.mode[up + on[0]] == r.mode_names.index("failsafe")
    after = r.time > t_down + 0.5
    assert after.sum() > 500  # at least 5 s on the ground
    # Stays where it landed (before: a climb at the descent rate, 5-7 m by the end).
    assert z[after].max() < 0.1
    # The vertical velocity error within 3 sigma of the filter's own standard deviation at
    # every sample (before: 15 sigma; now at most 0.9 sigma on these seeds).
    err = r.estimate[after, 8] - r.state[after, 8]
    sigma = np.sqrt(r.covariance_diag[after, 8])
    assert np.max(np.abs(err) / sigma) < 3.0
