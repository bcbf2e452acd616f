"""A measurement source registered from outside the package: checked at the door and in the
scenario, its Jacobian against finite differences through the compiled path the filters take
(its C callbacks behind the generated dispatchers), and docs/extending.md's "Add a sensor" run
as written, by both fused filters and as a plug-in of the command line."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from extending_helpers import DOC, check_plugin_validates, python_blocks

import quadnav
from quadnav.navigation.fused import N_FUSED, _retract, predict_measurement
from quadnav.navigation.rotations import _euler_jac, _rot_angles, _rot_euler
from quadnav.navigation.sources import (
    MAX_DIM,
    REGISTRY,
    plan_sources,
    source_fixes_position,
    source_h,
    source_jacobian,
    source_measure,
)
from quadnav.navigation.sources import outside as outside_sources
from quadnav.navigation.sources.outside import FIRST_CODE, register_source, stream_index
from quadnav.noise import stream_key
from quadnav.validation import ScenarioError


def _doc_blocks() -> list[str]:
    return python_blocks("Add a sensor")


@pytest.fixture
def clean_sources():
    """Registrations made by a test are taken back after it."""
    before = dict(outside_sources.OUTSIDE)
    yield
    outside_sources.OUTSIDE.clear()
    outside_sources.OUTSIDE.update(before)


@pytest.fixture
def rangefinder(clean_sources):
    """The docs' rangefinder, registered by running the page's first block."""
    namespace: dict = {}
    exec(compile(_doc_blocks()[0], str(DOC), "exec"), namespace)  # noqa: S102
    return namespace


def _scenario(**fields):
    return quadnav.load_scenario(
        "outage-barometer",
        {"barometer.preset": "none", "fusion.sources": ["rangefinder"], **fields},
    )


def test_registration_is_checked_at_the_door(rangefinder):
    mod = rangefinder["rangefinder"]
    with pytest.raises(ValueError, match="built in"):
        register_source(SimpleNamespace(**{**vars(mod), "NAME": "barometer"}))
    with pytest.raises(ValueError, match="lower-case"):
        register_source(SimpleNamespace(**{**vars(mod), "NAME": "Range Finder"}))
    with pytest.raises(ValueError, match="DIM must be"):
        register_source(SimpleNamespace(**{**vars(mod), "NAME": "wide", "DIM": MAX_DIM + 1}))
    with pytest.raises(TypeError, match="h must be compiled"):
        register_source(SimpleNamespace(**{**vars(mod), "NAME": "plain", "h": mod.h.py_func}))
    src = outside_sources.OUTSIDE["rangefinder"]
    assert src.code >= FIRST_CODE and not source_fixes_position(src.code)
    fixer = SimpleNamespace(**{**vars(mod), "NAME": "fixer", "FIXES_POSITION": True})
    register_source(fixer)
    assert source_fixes_position(outside_sources.OUTSIDE["fixer"].code)
    # the random stream is its name's, whatever the order of registration
    assert stream_index("rangefinder") == stream_index("rangefinder") != stream_index("fixer")


def test_the_scenario_names_registered_sources_for_a_fused_strategy(rangefinder):
    with pytest.raises(ScenarioError, match=r"fusion\.sources.*'sonar' is not a registered"):
        _scenario(**{"fusion.sources": ["sonar"]})
    with pytest.raises(ScenarioError, match="fused by 'fused-ekf' and 'fused-ukf' only"):
        _scenario(**{"estimator.strategy": "paper-switching", "imu.preset": "none"})
    with pytest.raises(ScenarioError, match="each source once"):
        _scenario(**{"fusion.sources": ["rangefinder", "rangefinder"]})
    assert _scenario().fusion.sources == ("rangefinder",)


def _bank(scenario):
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    keys["rangefinder"] = stream_key(0, stream_index("rangefinder"))
    return plan_sources(scenario, 100_000, keys, N_FUSED).bank  # 2,001 samples at 20 Hz


def _retracted(x, d):
    out = np.empty_like(x)
    R1 = _retract(x, _rot_euler(x[6], x[7], x[8]), _euler_jac(x[7], x[8]), d, out)
    out[6], out[7], out[8] = _rot_angles(R1)
    return out, np.array(R1)


def test_its_jacobian_matches_finite_differences_of_h_through_the_callbacks(rangefinder):
    bank = _bank(_scenario())
    assert bank.code.shape[0] == 1 and bank.code[0] >= FIRST_CODE
    code, par, a0 = bank.code[0], bank.par[0], bank.aid0[0]
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = np.zeros(N_FUSED)
        x[0:3] = (3.0, -2.0, rng.uniform(2.0, 30.0))
        x[3:6] = rng.standard_normal(3)
        x[6:9] = (rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-3.0, 3.0))
        rot = np.array(_rot_euler(x[6], x[7], x[8]))
        out = np.zeros(MAX_DIM)
        source_h(code, par, a0, x, rot, out)
        assert out[0] == pytest.approx(x[2] / (math.cos(x[6]) * math.cos(x[7])), rel=1e-12)
        H = np.zeros((MAX_DIM, N_FUSED))
        source_jacobian(code, par, a0, x, rot, H)
        num = np.zeros(N_FUSED)
        for j in range(N_FUSED):
            d = np.zeros(N_FUSED)
            d[j] = 1e-6
            hp, hm = np.zeros(MAX_DIM), np.zeros(MAX_DIM)
            source_h(code, par, a0, *_retracted(x, d), hp)
            source_h(code, par, a0, *_retracted(x, -d), hm)
            num[j] = (hp[0] - hm[0]) / 2e-6
        np.testing.assert_allclose(H[0], num, atol=1e-6)
        assert np.all(H[1:] == 0.0)


def test_its_sensor_side_draws_what_its_covariance_says(rangefinder):
    """Through the callback: slant range plus noise of the datasheet's sigma, none past its
    range or tilt."""
    bank = _bank(_scenario())
    code, par = bank.code[0], bank.par[0]
    x_true = np.zeros(12)
    x_true[2], x_true[3] = 12.0, 0.2
    world = np.zeros((0, 7))
    z, R = np.zeros(MAX_DIM), np.zeros((MAX_DIM, MAX_DIM))
    rows = bank.noise[bank.row0[0] : bank.row0[0] + 2000]
    assert rows.shape[0] == 2000
    got = []
    for e in rows:
        assert source_measure(code, par, e, x_true, world, z, R)
        got.append(z[0])
    sigma = math.sqrt(R[0, 0])
    assert sigma == pytest.approx(0.025)
    err = np.array(got) - 12.0 / math.cos(0.2)
    assert abs(err.mean()) < 4 * sigma / math.sqrt(len(err))
    assert err.std() == pytest.approx(sigma, rel=0.1)
    x_true[3] = 0.7  # 40 deg of roll
    assert not source_measure(code, par, rows[0], x_true, world, z, R)
    x_true[3], x_true[2] = 0.0, 41.0
    assert not source_measure(code, par, rows[0], x_true, world, z, R)


def test_both_filters_predict_it_alike_where_it_is_nearly_linear(rangefinder):
    from quadnav.navigation.fused import FUSED_EKF, FUSED_UKF, make_fusion_workspace

    s = _scenario()
    bank = _bank(s)
    fc = s.fusion.consts()
    x = np.zeros(N_FUSED)
    x[2], x[6] = 10.0, 0.05
    P = np.diag(np.full(N_FUSED, 1e-10))  # small enough for h to be linear across it
    out = []
    for kind in (FUSED_EKF, FUSED_UKF):
        ws = make_fusion_workspace(N_FUSED)
        ws.R[0, 0] = 0.025**2
        predict_measurement(kind, x, P, bank.code[0], bank.par[0], bank.aid0[0], 1, fc, ws)
        out.append((ws.zpred[0], ws.S[0, 0]))
    assert out[1][0] == pytest.approx(out[0][0], rel=1e-6)
    assert out[1][1] == pytest.approx(out[0][1], rel=1e-3)


@pytest.mark.slow
def test_the_docs_sensor_runs_as_written(rangefinder, capsys):
    """The page's flights: through the outage the rangefinder holds the height that drifts
    without a vertical aid; the page shows what it printed; the same seed, the same flight;
    the fused UKF flies it too."""
    exec(compile(_doc_blocks()[1], str(DOC), "exec"), rangefinder)  # noqa: S102
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "height error" in ln]
    assert len(lines) == 2
    text = DOC.read_text(encoding="utf-8")
    assert f"    {lines[0]}\n    {lines[1]}\n" in text
    worst = [float(ln.split("up to ")[1].split(" m")[0]) for ln in lines]
    assert worst[1] < worst[0] / 5 and worst[1] < 0.05
    ranged = rangefinder["ranged"]
    a, b = quadnav.simulate(ranged, seed=2), quadnav.simulate(ranged, seed=2)
    assert np.array_equal(a.estimate, b.estimate) and a.events == b.events
    ukf = quadnav.simulate(ranged.with_overrides({"estimator.strategy": "fused-ukf"}), seed=2)
    out = (ukf.time >= 70.0) & (ukf.time < 90.0)
    assert ukf.end_reason == "completed"
    assert np.abs(ukf.estimate[out, 2] - ukf.state[out, 2]).max() < 0.05


def test_the_docs_sensor_is_a_plugin_of_the_command_line(tmp_path):
    settings = [
        "outage-barometer", "--set", "barometer.preset=none",
        "--set", 'fusion.sources=["rangefinder"]',
    ]  # fmt: skip
    check_plugin_validates(tmp_path, _doc_blocks()[0], settings, "rangefinder")
