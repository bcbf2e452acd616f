"""A GNSS threat registered from outside the package: checked at the door and in the
scenario, the receiver's output handed over and taken back without loss, what it writes is
what the receiver reports, and docs/extending.md's "Add a threat" runs as written (from Python
and as a plug-in of the command line)."""

import numpy as np
import pytest
from extending_helpers import DOC, check_plugin_validates, python_blocks
from numba import njit

import quadnav
from quadnav.navigation.registry import G_NEW, G_SATS
from quadnav.sim import threats
from quadnav.sim.threats import register_threat
from quadnav.validation import ScenarioError

ARRAYS = ("time", "state", "estimate", "covariance_diag", "satellites", "fix_type", "eph", "mode")


def _doc_blocks() -> list[str]:
    return python_blocks("Add a threat")


@pytest.fixture
def clean_threats():
    """Registrations made by a test are taken back after it."""
    before = dict(threats.THREATS), dict(threats._BY_KEY)
    yield
    threats.THREATS.clear()
    threats.THREATS.update(before[0])
    threats._BY_KEY.clear()
    threats._BY_KEY.update(before[1])


@njit
def _untouched(t, epoch, consts, x_true, gnss):
    pass


@njit
def _blackout(t, epoch, consts, x_true, gnss):
    """No fix from the window's start, and a satellite count the receiver never reports."""
    gnss[G_NEW] = 0.0
    gnss[G_SATS] = consts[0]
    consts[1][epoch] = t  # its own record of the epochs it saw


def _blackout_start(scenario, rng):
    return (2.0, np.full(int(scenario.physics.duration_s * scenario.gps.rate_hz) + 2, np.nan))


def _none_start(scenario, rng):
    return ()


def _urban(**fields):
    return quadnav.load_scenario(
        "urban-delivery",
        {"estimator.strategy": "fused-ekf", "physics.duration_s": 12.0, **fields},
    )


def test_registration_is_checked_at_the_door(clean_threats):
    with pytest.raises(ValueError, match="lower-case"):
        register_threat("My Storm", _untouched, _none_start)
    with pytest.raises(TypeError, match="must be a function"):
        register_threat("storm", 3, _none_start)
    with pytest.raises(TypeError, match="start must be callable"):
        register_threat("storm", _untouched, None)
    register_threat("untouched", _untouched, _none_start, "does nothing")
    key = threats.THREATS["untouched"].key
    assert key.startswith("untouched@") and not threats.is_builtin_threat_key(key)
    assert threats.is_builtin_threat_key(threats.NO_THREAT)


def test_the_scenario_names_a_registered_threat_or_says_which_there_are(clean_threats):
    with pytest.raises(ScenarioError, match=r"faults\.gnss_custom\.threat.*'nowhere'.*not a"):
        _urban(**{"faults.gnss_custom.threat": "nowhere", "faults.gnss_custom.start_s": 1.0})
    with pytest.raises(ScenarioError, match="name the registered threat"):
        _urban(**{"faults.gnss_custom.start_s": 1.0})
    register_threat("untouched", _untouched, _none_start)
    sc = _urban(**{"faults.gnss_custom.threat": "untouched", "faults.gnss_custom.start_s": 1.0})
    assert "gnss_custom" in sc.faults.threats()
    # Without its start the threat is off, and so is its loop.
    off = _urban(**{"faults.gnss_custom.threat": "untouched"})
    assert off.faults.threats() == ()


def test_a_start_that_fails_is_one_error_naming_the_threat(clean_threats):
    def broken(scenario, rng):
        raise RuntimeError("no storm today")

    register_threat("broken", _untouched, broken)
    sc = _urban(**{"faults.gnss_custom.threat": "broken", "faults.gnss_custom.start_s": 1.0})
    with pytest.raises(ScenarioError, match="'broken': its start failed: no storm today"):
        quadnav.simulate(sc, seed=0)


@pytest.mark.slow  # compiles the loop for two threats, without the cache
def test_what_a_threat_writes_is_what_the_receiver_reports(clean_threats):
    """A threat that writes nothing flies the flight without it, to the bit (the output is
    handed over and taken back without loss); one that drops the fix from its window's start
    leaves the receiver without one there, reporting the count it wrote, and sees every epoch
    of its window once."""
    register_threat("untouched", _untouched, _none_start)
    register_threat("blackout", _blackout, _blackout_start)
    plain = quadnav.simulate(_urban(), seed=1)
    same = quadnav.simulate(
        _urban(**{"faults.gnss_custom.threat": "untouched", "faults.gnss_custom.start_s": 2.0}),
        seed=1,
    )
    for name in ARRAYS:
        assert np.array_equal(getattr(plain, name), getattr(same, name), equal_nan=True), name
    assert plain.events == same.events

    window = {"faults.gnss_custom.start_s": 6.0, "faults.gnss_custom.duration_s": 3.0}
    dark = _urban(**{"faults.gnss_custom.threat": "blackout", **window})
    res = quadnav.simulate(dark, seed=1)
    inside = (res.time >= 6.1) & (res.time < 9.0)
    before = res.time < 5.9
    assert np.all(res.fix_type[inside] == 0) and np.all(res.satellites[inside] == 2)
    assert np.any(res.fix_type[before] == 3) and np.all(res.satellites[before] != 2)
    # the fused filter fuses no fix there: its horizontal uncertainty only grows
    var = res.covariance_diag[inside, 0] + res.covariance_diag[inside, 1]
    assert np.all(np.diff(var) >= 0.0) and var[-1] > 1.3 * var[0]


@pytest.mark.slow  # compiles the loop for the threat, without the cache
def test_a_plain_python_threat_flies_the_flight_of_its_compiled_twin(clean_threats):
    """The prototyping path: the same function, not compiled, called through objmode at
    every epoch of its window, writes the same receiver output."""
    register_threat("blackout", _blackout, _blackout_start)
    register_threat("blackout-python", _blackout.py_func, _blackout_start)
    window = {"faults.gnss_custom.start_s": 4.0, "faults.gnss_custom.duration_s": 2.0}
    runs = [
        quadnav.simulate(_urban(**{"faults.gnss_custom.threat": name, **window}), seed=2)
        for name in ("blackout", "blackout-python")
    ]
    for name in ARRAYS:
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name), equal_nan=True)
    assert np.any(runs[1].fix_type == 0)


@pytest.mark.slow
def test_the_docs_threat_runs_as_written(clean_threats, capsys):
    """The "Add a threat" example: the storm's fix wanders while its covariance does not, so
    the fused EKF's estimate errs further and its NEES leaves the bound; the same seed gives
    the same flight."""
    namespace: dict = {}
    exec(compile("\n".join(_doc_blocks()), str(DOC), "exec"), namespace)  # noqa: S102
    lines = capsys.readouterr().out.split("\n")
    calm = next(line for line in lines if line.startswith("calm "))
    storm = next(line for line in lines if line.startswith("storm "))
    _, end_c, err_c, in_c = calm.split()
    _, end_s, err_s, in_s = storm.split()
    assert end_c == "completed" and float(in_c) >= 0.9
    assert float(err_s) > 2 * float(err_c) and float(in_s) < 0.5
    # the page says what it printed
    assert f"    {calm}\n    {storm}\n" in DOC.read_text(encoding="utf-8")
    again = quadnav.simulate(namespace["storm"], seed=3)
    first = quadnav.simulate(namespace["storm"], seed=3)
    assert np.array_equal(again.estimate, first.estimate)


def test_the_docs_threat_is_a_plugin_of_the_command_line(tmp_path):
    """The first block saved as a file is a plug-in: ``quadnav validate`` takes a scenario
    flying it; without the plug-in the name is one line and exit status 2."""
    settings = [
        "urban-delivery", "--set", "faults.gnss_custom.threat=ionospheric-storm",
        "--set", "faults.gnss_custom.start_s=10",
    ]  # fmt: skip
    check_plugin_validates(tmp_path, _doc_blocks()[0], settings, "ionospheric-storm")
