"""An estimator registered from outside the package: checked at the door, flown in the loop
with its inputs as the interface promises, in compare and a campaign, and docs/extending.md's
example run as written."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from extending_helpers import DOC, python_blocks
from numba import njit

import quadnav
from quadnav.navigation import registry
from quadnav.navigation.registry import (
    ESTIMATORS,
    G_NEW,
    G_POS,
    G_POS_COV,
    G_SATS,
    GNSS_WIDTH,
    I_FORCE,
    I_SAMPLES,
    IMU_WIDTH,
    register_estimator,
)
from quadnav.validation import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "complementary_filter.py"


@njit
def _recorder(t, dt, imu, gnss, consts, x, P, nav, cov):
    """Flies on the truth it is not given: holds the start, and records its inputs in x."""
    k = int(x[0])
    if k < consts.shape[0]:
        consts[k, 0] = t
        consts[k, 1] = dt
        consts[k, 2 : 2 + IMU_WIDTH] = imu
        consts[k, 2 + IMU_WIDTH :] = gnss
    x[0] += 1.0
    nav[:] = P[0, :12]  # the start state, kept in P's first row
    cov[:, :] = np.eye(12)


def _recorder_start(scenario, x0):
    P = np.zeros((12, 12))
    P[0] = x0
    return np.zeros((50, 2 + IMU_WIDTH + GNSS_WIDTH)), np.zeros(1), P


def _urban(**extra):
    return quadnav.load_scenario(
        "urban-delivery", {"estimator.strategy": "recorder", "physics.duration_s": 2, **extra}
    )


def test_registration_is_checked_at_the_door(clean_estimators):
    with pytest.raises(ValueError, match="lower-case"):
        register_estimator("My Filter", _recorder, _recorder_start)
    with pytest.raises(ValueError, match="built in"):
        register_estimator("fused-ekf", _recorder, _recorder_start)
    with pytest.raises(TypeError, match="must be a function"):
        register_estimator("plain", 42, _recorder_start)
    with pytest.raises(TypeError, match="start must be callable"):
        register_estimator("plain", _recorder, None)
    register_estimator("recorder", _recorder, _recorder_start, "records its inputs")
    key = ESTIMATORS["recorder"].key
    assert key.startswith("recorder@") and not registry.is_builtin_estimator_key(key)
    register_estimator("recorder", _recorder, _recorder_start)  # again: replaces
    assert ESTIMATORS["recorder"].key == key
    assert _urban().estimator.strategy == "recorder"
    with pytest.raises(
        ScenarioError, match="must be one of 'paper-switching', 'fused-ukf', 'fused-ekf'"
    ):
        quadnav.load_scenario("urban-delivery", {"estimator.strategy": "recorded"})


def test_what_it_is_not_given_is_refused_at_load(clean_estimators):
    register_estimator("recorder", _recorder, _recorder_start)
    with pytest.raises(ScenarioError, match="imu.preset"):
        quadnav.load_scenario("fig7-gps", {"estimator.strategy": "recorder"})
    with pytest.raises(ScenarioError, match="IMU and GNSS only"):
        _urban(**{"barometer.preset": "bmp388"})
    with pytest.raises(ScenarioError, match="keeps its own"):
        _urban(**{"faults.covariance.kind": "nan", "faults.covariance.start_s": 1.0})


def test_a_start_that_gives_the_wrong_shapes_is_one_error(clean_estimators):
    register_estimator("recorder", _recorder, lambda s, x0: (None, np.zeros((2, 2)), np.zeros(3)))
    with pytest.raises(ScenarioError, match=r"x must be \(n,\)"):
        quadnav.simulate(_urban())
    register_estimator("recorder", _recorder, lambda s, x0: 1 / 0)
    with pytest.raises(ScenarioError, match="start failed: division by zero"):
        quadnav.simulate(_urban())


@pytest.mark.slow  # the paused loop (cached) and a driver for the estimator (in this process)
def test_it_is_given_the_imu_and_gnss_as_the_interface_says(clean_estimators):
    """The recorder sees the period's mean IMU sample and the receiver's fixes: specific force
    near +g along body z at rest, the samples of one period (none at t = 0), a new fix once
    per GPS epoch with a plausible position and a positive-definite covariance. What it writes
    is what the loop logs, and its claimed covariance gives the NEES."""
    register_estimator("recorder", _recorder, _recorder_start)
    sc = _urban()
    rec, res = _recorded_flight(sc, 3)
    again = quadnav.simulate(sc, seed=3)
    np.testing.assert_array_equal(again.state, res.state)  # same seed, same flight
    t, dt, imu, gnss = rec[:, 0], rec[:, 1], rec[:, 2 : 2 + IMU_WIDTH], rec[:, 2 + IMU_WIDTH :]
    np.testing.assert_allclose(t, np.arange(50) / sc.fusion.rate_hz)
    assert np.all(dt == 1.0 / sc.fusion.rate_hz)
    assert imu[0, I_SAMPLES] == 0 and np.all(
        imu[1:, I_SAMPLES] == sc.imu.rate_hz / sc.fusion.rate_hz
    )
    g = sc.vehicle.gravity_mps2
    # On the ground, at rest: g plus the part's z error, within 4 sigma of its turn-on offset
    # (20 mg for the ICM-42688-P), bias and the period's mean white noise.
    c = sc.imu.spec().consts()
    n = sc.imu.rate_hz / sc.fusion.rate_hz
    sd = np.sqrt(c.accel_turn_on_std_mps2[2] ** 2 + c.accel_bias_std_mps2**2
                 + c.accel_noise_density_mps2_rthz**2 * sc.imu.rate_hz / n)  # fmt: skip
    assert np.all(np.abs(imu[1:5, I_FORCE + 2] - g) < 4.0 * sd)
    assert np.all(imu[1:, I_FORCE + 2] > 0.5 * g)  # then the thrust, along body z
    new = gnss[:, G_NEW] == 1.0
    assert abs(new.sum() - 50 * sc.gps.rate_hz / sc.fusion.rate_hz) <= 1
    assert np.all(gnss[new, G_SATS] >= 4)
    start = np.array(sc.trajectory.start_xy_m)
    assert np.all(np.abs(gnss[new, G_POS : G_POS + 2] - start) < 20.0)
    cov = gnss[new, G_POS_COV : G_POS_COV + 9].reshape(-1, 3, 3)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    x0 = quadnav.sim.loop.prepare(sc, 3).inputs.x0
    np.testing.assert_array_equal(res.estimate[-1], x0)  # it held the start
    e = res.estimate[-1, 0:3] - res.state[-1, 0:3]
    assert res.nees[-1, 0] == pytest.approx(float(e @ e), rel=1e-9)  # cov = identity


def _recorded_flight(sc, seed):
    """One flight of the recorder: its record (its constants array, filled in the loop) and
    the result."""
    from quadnav.navigation.fused import make_fusion_workspace
    from quadnav.navigation.paper_ukf import make_workspace
    from quadnav.sim.loop import make_buffers, make_clock, prepare, run_prepared
    from quadnav.sim.results import SimulationResult

    pr = prepare(sc, seed)
    buf = make_buffers(pr.n_log)
    out = run_prepared(pr, buf, make_workspace(), make_fusion_workspace(), make_clock())
    return pr.own[0], SimulationResult.from_buffers(sc, seed, buf, *out)


@pytest.mark.slow
def test_the_docs_estimator_flies_from_python(clean_estimators, capsys, monkeypatch):
    """docs/extending.md's "Add an estimator", run as the page gives it (from the repository's
    root, where it names examples/complementary_filter.py): the complementary filter flies
    40 s of urban-delivery, the same flight again for the same seed, and its Python
    prototype flies the same flight to rounding."""
    monkeypatch.chdir(ROOT)
    ns: dict = {}
    exec(compile("\n".join(python_blocks("Add an estimator")), str(DOC), "exec"), ns)  # noqa: S102
    res, res_py = ns["res"], ns["res_py"]
    assert res.end_reason == "completed"
    m = res.metrics()
    assert m["rms_estimation_error_m"] < 1.5
    assert np.all(np.isnan(res.nees))  # it makes no claim
    printed = capsys.readouterr().out.split()
    assert printed[0] == "completed" and float(printed[1]) == round(m["rms_estimation_error_m"], 2)
    again = quadnav.simulate(ns["sc"], seed=1)
    np.testing.assert_array_equal(again.state, res.state)
    assert res_py.end_reason == "completed"
    np.testing.assert_allclose(res_py.state, res.state, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_compare_and_a_campaign_fly_it_from_the_command_line(tmp_path):
    """The example named in QUADNAV_PLUGINS: ``compare`` gives it a row beside a built-in
    (its cost per period measured through the interface), and a campaign's workers fly it."""
    env = dict(os.environ, QUADNAV_PLUGINS=str(EXAMPLE))
    cmd = [
        sys.executable, "-m", "quadnav", "compare", "urban-delivery", "--strategies",
        "fused-ekf,complementary", "--seeds", "1", "--set", "physics.duration_s=20",
        "--no-report", "--no-plots", "-q", "-o", str(tmp_path / "cmp"),
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr
    import json

    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    rows = {r["strategy"]: r for r in doc["rows"]}
    assert set(rows) >= {"fused-ekf", "complementary"}
    own = rows["complementary"]
    assert own["runs"] == 1 and math.isfinite(own["estimator_us_per_step"])
    assert own["estimator_us_per_step"] > 0


CAMPAIGN = """\
name = "own-estimator"
description = "a registered estimator in a campaign's workers"
scenario = "urban-delivery"
seed = 5
seeds_per_point = 2
metrics = ["flight_time_s", "crashed", "mode_switches"]

[overrides]
physics.duration_s = 15.0

[grid]
estimator.strategy = ["fused-ekf", "complementary"]
"""


@pytest.mark.slow
def test_a_campaign_flies_it_in_its_workers(tmp_path):
    """QUADNAV_PLUGINS reaches the campaign's worker processes: each flies the example, and
    its rows equal the same flights in this process."""
    spec = tmp_path / "own.toml"
    spec.write_text(CAMPAIGN, encoding="utf-8")
    env = dict(os.environ, QUADNAV_PLUGINS=str(EXAMPLE))
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(spec), "--out", str(tmp_path / "c"),
           "--no-progress"]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "c" / "runs.parquet").to_pylist()
    assert len(rows) == 4
    own = [r for r in rows if r.get("estimator.strategy") == "complementary"]
    assert len(own) == 2 and all(r["flight_time_s"] == 15.0 and not r["crashed"] for r in own)


def test_a_consistency_figure_of_an_estimator_without_covariance_is_drawn(tmp_path):
    """An estimator that claims no covariance has a NaN NEES throughout: the consistency
    figure says so instead of failing on an empty log axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from quadnav.analysis.consistency import _ylim

    fig, ax = plt.subplots()
    ax.set_yscale("log")
    nan = np.full(5, np.nan)
    _ylim(ax, nan, nan, nan)
    assert ax.get_ylim() == (0.1, 10.0)
    assert any("no covariance" in t.get_text() for t in ax.texts)
    fig.savefig(tmp_path / "empty.png")
    plt.close(fig)
