"""A first run's compile on two cores (quadnav.sim.compiling): the two halves type exactly what
the loop calls, the helper's half reaches the cache, and the results do not change."""

import importlib
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numba
import numpy as np
import pytest

import quadnav
from quadnav.analysis.metrics import distance_to_polyline
from quadnav.navigation.fused import make_fusion_workspace
from quadnav.navigation.paper_ukf import make_workspace
from quadnav.sim.compiling import AFTER_THE_LOOP, jobs, type_only
from quadnav.sim.loop import (
    estimator_typing,
    kernel_call,
    make_buffers,
    make_clock,
    prepare,
    type_stages,
)

SHORT = {"physics.duration_s": 6.0}


def _key_and_types(name: str, overrides: dict) -> tuple:
    pr = prepare(quadnav.load_scenario(name, {**SHORT, **overrides}), 0)
    kernel, args, _ = kernel_call(
        pr, make_buffers(pr.n_log), make_workspace(), make_fusion_workspace(), make_clock()
    )
    return pr.key, tuple(numba.typeof(a) for a in args)


@pytest.mark.parametrize(
    "name, overrides",
    [("fig7-gps", {}), ("urban-delivery", {"estimator.strategy": "fused-ekf"})],
    ids=["paper", "fused"],
)
@pytest.mark.slow
def test_both_halves_type_as_the_loop_calls(name, overrides):
    """Typing the estimate stage alone, and the loop with stand-ins for it, both succeed for
    the loop's own argument types (a stand-in whose arguments drifted from the stage's would
    fail to type here); with the suite's cache both only load what they call."""
    key, sig = _key_and_types(name, overrides)
    type_only(estimator_typing(*key), sig)
    type_stages(key, sig)
    # The stand-ins are gone again: a loop compiled after this calls the real estimator.
    from quadnav.sim import loop, stages

    assert loop.estimate_paper is stages.estimate_paper
    assert loop.estimate_fused is stages.estimate_fused


def test_what_the_helper_compiles_after_the_loop_is_what_the_run_calls():
    """Each function of AFTER_THE_LOOP is called with its listed types only, whatever the
    arrays it is given (read-only, strided, integer): else the helper's work would be lost."""
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    path.flags.writeable = False
    points = np.arange(24, dtype=np.int64).reshape(6, 4)[:, 1:3]  # strided, integer
    expected = [2.0, 5.0, 1.0, 5.0, math.sqrt(113.0), math.sqrt(265.0)]
    assert distance_to_polyline(points, path) == pytest.approx(expected, rel=1e-12)
    for module, name, arg_types in AFTER_THE_LOOP:
        fn = getattr(importlib.import_module(module), name)
        assert [tuple(s) for s in fn.signatures] == [tuple(arg_types)], name


def test_jobs_follows_the_environment_and_the_thread(monkeypatch):
    monkeypatch.setenv("QUADNAV_COMPILE_JOBS", "1")
    assert jobs() == 1
    monkeypatch.setenv("QUADNAV_COMPILE_JOBS", "2")
    assert jobs() == 2
    monkeypatch.delenv("QUADNAV_COMPILE_JOBS")
    seen = []
    worker = threading.Thread(target=lambda: seen.append(jobs()))
    worker.start()
    worker.join()
    assert seen == [1]  # a campaign's worker thread compiles on its own core


@pytest.mark.parametrize("value", ["two", "0", "-1", "1.5", "\u00b2"])
def test_a_bad_job_count_is_refused(monkeypatch, value):
    monkeypatch.setenv("QUADNAV_COMPILE_JOBS", value)
    with pytest.raises(ValueError, match="QUADNAV_COMPILE_JOBS=.*whole number"):
        jobs()


@pytest.mark.slow
def test_a_bad_job_count_is_named_in_one_line():
    """The command line says so in one line (a non-ASCII value, the hardest to print)."""
    env = dict(os.environ, QUADNAV_COMPILE_JOBS="\u00b2")
    done = subprocess.run(
        [sys.executable, "-m", "quadnav", "scenarios"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "QUADNAV_COMPILE_JOBS=" in done.stderr, done.stderr


@pytest.mark.slow
def test_a_first_run_on_two_cores_caches_everything_and_flies_the_same(tmp_path):
    """With an empty cache: the helper compiles the other stages' callees into the cache,
    this process the estimator's and the loop, which is cached too; the flight is the same,
    bit for bit, as with the suite's cache (compiled in one process)."""
    cache = tmp_path / "cache"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), QUADNAV_COMPILE_JOBS="2")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "quadnav", "run", "fig7-gps", "--set", "physics.duration_s=6"]
    subprocess.run([*cmd, "-o", str(out), "--no-plots", "-q"], env=env, check=True)
    cached = {p.name.split("-")[0] for p in cache.rglob("*.nbi")}
    assert "loop._make_kernel.locals.run_kernel" in cached  # the loop
    assert "stages.sense_gnss" in cached  # the helper's half
    assert "stages.paper_ukf_step" in cached  # this process's half
    here = quadnav.simulate(quadnav.load_scenario("fig7-gps", SHORT), seed=None).metrics()
    here = {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in here.items()}
    written = json.loads(Path(out, "metrics.json").read_text())["metrics"]
    assert written == json.loads(json.dumps(here))
