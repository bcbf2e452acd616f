"""quadnav.simulate_many: a batch of seeds in the same buffers, each run bit for bit the one
quadnav.simulate flies."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import quadnav
from quadnav import ScenarioError, load_scenario, simulate, simulate_many


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
    assert a.events == b.events and a.end_reason == b.end_reason and a.seed == b.seed


def test_each_run_of_a_batch_is_the_single_run_bit_for_bit():
    """urban-delivery's runs end at different times (collisions): a longer run before a
    shorter one leaves nothing of itself in the shorter one's result."""
    sc = load_scenario("urban-delivery")
    seeds = [3, 0, 7, 0]
    batch = simulate_many(sc, seeds)
    assert len(batch) == len(seeds)
    for seed, res in zip(seeds, batch, strict=True):
        _same(res, simulate(sc, seed))
    assert len({r.time.shape[0] for r in batch}) > 1  # runs of different lengths
    # each result owns its arrays: the next run did not overwrite the first
    assert not np.shares_memory(batch[0].state, batch[1].state)


def test_reduce_gets_each_run_and_lean_logs_give_the_same_metrics():
    sc = load_scenario("fig9-multimode", {"physics.duration_s": 20.0, "gps.denial.start_s": 5.0})
    want = [simulate(sc, s).metrics() for s in (1, 2)]
    for lean in (False, True):
        got = simulate_many(sc, (s for s in (1, 2)), reduce=lambda r: r.metrics(), lean=lean)
        for a, b in zip(got, want, strict=True):
            assert a.keys() == b.keys()
            for k in a:  # NaN (a metric with nothing to measure) is equal to NaN here
                assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k


def test_a_scenario_name_and_no_seeds():
    assert simulate_many("fig7-gps", []) == []
    assert quadnav.simulate_many is simulate_many


@pytest.mark.parametrize("seeds", [[1, -1], [2**63], [1.5]])
def test_a_bad_seed_is_refused_before_anything_flies(seeds):
    with pytest.raises(ScenarioError) as err:
        simulate_many("fig7-gps", seeds)
    assert str(err.value).startswith("seed:") and "\n" not in str(err.value)


def test_wrong_arguments_say_what_is_wrong():
    with pytest.raises(TypeError, match="seeds must be integers"):
        simulate_many("fig7-gps", "12")
    with pytest.raises(ValueError, match="lean=True needs reduce"):
        simulate_many("fig7-gps", [1], lean=True)


def test_a_batch_says_how_far_it_is_and_how_long_it_took():
    import io
    import time

    from quadnav.sim.many import BatchProgress

    out = io.StringIO()  # not a terminal: a line at most every 5 s
    with BatchProgress("urban", 3, delay_s=0.0, stream=out) as bar:
        time.sleep(0.2)
        bar.done = 3
    lines = out.getvalue().splitlines()
    assert lines[0] == "urban: 0 of 3 runs (0 s)"
    assert lines[-1].startswith("urban: 3 runs in ") and lines[-1].endswith(" s")


def test_a_short_batch_with_progress_says_nothing(capsys):
    sc = load_scenario("fig7-gps", {"physics.duration_s": 2.0})
    assert len(simulate_many(sc, [1, 2], progress=True)) == 2
    assert capsys.readouterr().err == ""
