"""docs/extending.md's worked examples run as written, and registering a controller from
outside the package is checked at the door."""

import os
import subprocess
import sys

import numpy as np
import pytest
from extending_helpers import DOC, python_blocks
from numba import njit

import quadnav
from quadnav.control import registry
from quadnav.control.registry import CONTROLLERS, register_controller


def _python_blocks(section: str) -> str:
    """The ``python`` code blocks of one ``##`` section of docs/extending.md, joined."""
    return "\n".join(python_blocks(section))


@pytest.fixture
def clean_registry():
    """Registrations made by a test are taken back after it."""
    before = dict(CONTROLLERS), dict(registry._BY_KEY)
    yield
    CONTROLLERS.clear()
    CONTROLLERS.update(before[0])
    registry._BY_KEY.clear()
    registry._BY_KEY.update(before[1])


@njit
def _hold(ref, ref_vel, nav, memory, dt, saturated, consts, vp, u_cmd, att_des):
    u_cmd[0] = vp.mass_kg * vp.gravity_mps2
    for j in range(3):
        u_cmd[1 + j] = 0.0
        att_des[j] = 0.0


def test_registration_is_checked_at_the_door(clean_registry):
    with pytest.raises(ValueError, match="lower-case"):
        register_controller("My Law", _hold, ())
    with pytest.raises(ValueError, match="built in"):
        register_controller("pid", _hold, ())
    with pytest.raises(TypeError, match="must be a function"):
        register_controller("plain", 42, ())
    register_controller("hold", _hold, (), "thrust for the weight, no torque")
    key = CONTROLLERS["hold"].key
    assert key.startswith("hold@") and not registry.is_builtin_key(key)
    assert registry.is_builtin_key("pid")
    register_controller("hold", _hold, ())  # again: replaces, the same code the same key
    assert CONTROLLERS["hold"].key == key
    assert quadnav.load_scenario("fig7-gps", {"control.law": "hold"}).control.law == "hold"


def test_a_plugin_that_cannot_be_imported_is_one_line_and_exit_2(tmp_path):
    env = dict(os.environ, QUADNAV_PLUGINS="no_such_module_anywhere")
    out = subprocess.run(
        [sys.executable, "-m", "quadnav", "validate", "fig7-gps"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "QUADNAV_PLUGINS" in lines[0] and "no_such_module" in lines[0]


@pytest.mark.slow
def test_the_docs_controller_flies_from_python(clean_registry, capsys):
    """The "Add a controller" example, run as the page gives it: it registers a small-angle
    PD controller and flies fig7-gps with it; the flight completes and follows the path."""
    namespace: dict = {}
    exec(compile(_python_blocks("Add a controller"), str(DOC), "exec"), namespace)  # noqa: S102
    res = namespace["res"]
    assert res.end_reason == "completed"
    assert res.metrics()["rms_horizontal_tracking_error_m"] < 1.0
    printed = capsys.readouterr().out.split()
    assert printed[0] == "completed"
    again = quadnav.simulate(namespace["sc"], seed=1)
    np.testing.assert_array_equal(again.state, res.state)
    # The same function in Python, through objmode: the same flight to rounding.
    res_py = namespace["res_py"]
    assert res_py.end_reason == "completed" and printed[2] == "completed"
    np.testing.assert_allclose(res_py.state, res.state, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_the_docs_controller_flies_from_the_command_line(tmp_path):
    """The same example as a plug-in file named in QUADNAV_PLUGINS: ``quadnav run`` flies it."""
    code = _python_blocks("Add a controller").split("sc = quadnav.load_scenario")[0]
    plugin = tmp_path / "my_controllers.py"
    plugin.write_text(code, encoding="utf-8")
    env = dict(os.environ, QUADNAV_PLUGINS=str(plugin))
    cmd = [
        sys.executable, "-m", "quadnav", "run", "fig7-gps", "--set", "control.law=small-angle-pd",
        "--set", "physics.duration_s=30", "-o", str(tmp_path / "out"),
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "out").is_dir()
