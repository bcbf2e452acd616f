"""Progress while Numba compiles: the process's compile notice, and a run's progress line."""

import io
import threading
import time
from types import SimpleNamespace

import numpy as np
from numba import njit
from numba.core import event

from quadnav.progress import CompileNotice, RunProgress, active_notice, announce_compiles


def _event(name):
    def f():
        pass

    f.__name__ = name
    return SimpleNamespace(data={"dispatcher": SimpleNamespace(py_func=f)})


def test_notice_says_what_compiles_after_a_delay_then_how_long_it_took():
    out = io.StringIO()
    notice = CompileNotice(out, delay_s=2.0, every_s=15.0)
    notice.on_start(_event("run_kernel"))
    notice.on_start(_event("paper_ukf_step"))
    t0 = notice.started
    notice.poll(t0 + 1.0)  # a short compile says nothing
    assert out.getvalue() == ""
    notice.poll(t0 + 2.5)
    notice.poll(t0 + 10.0)  # not again before every_s
    assert out.getvalue().splitlines() == [
        "quadnav: compiling run_kernel (once on this machine, then cached) ..."
    ]
    notice.poll(t0 + 18.0)
    assert out.getvalue().splitlines()[-1] == (
        "quadnav: ... compiling paper_ukf_step (18 s, 2 functions so far)"
    )
    notice.on_end(None)  # paper_ukf_step done: still compiling run_kernel
    assert notice.compiling and notice.current == "run_kernel"
    notice.on_end(None)
    last = out.getvalue().splitlines()[-1]
    assert last.startswith("quadnav: compiled run_kernel in ") and last.endswith("(2 functions)")
    assert not notice.compiling


def test_a_labelled_function_is_named_by_its_label_and_counts_are_plural_only_above_one():
    from quadnav.progress import LABELS, label_compiles
    from quadnav.sim.loop import KernelKey, describe_key

    def run_kernel():
        pass

    dispatcher = SimpleNamespace(py_func=run_kernel)
    key = KernelKey("fused", True, True, False, True, "pid")
    label_compiles(dispatcher, describe_key(key))
    try:
        out = io.StringIO()
        notice = CompileNotice(out, delay_s=0.0)
        notice.on_start(SimpleNamespace(data={"dispatcher": dispatcher}))
        notice.poll()
        notice.on_end(None)
        first, last = out.getvalue().splitlines()
        label = "the loop for the fused filters, IMU part, GNSS from geometry, failsafe"
        assert first == f"quadnav: compiling {label} (once on this machine, then cached) ..."
        assert last.startswith(f"quadnav: compiled {label} in ") and last.endswith("(1 function)")
    finally:
        LABELS.pop(id(run_kernel), None)
    assert describe_key(KernelKey("mine@3f2a", False, False, False, False, "hold@9c")) == (
        "the loop for estimator 'mine', controller 'hold'"
    )


def test_a_short_compile_leaves_no_line_at_all():
    out = io.StringIO()
    notice = CompileNotice(out, delay_s=2.0)
    notice.on_start(_event("small"))
    notice.poll(notice.started + 0.5)
    notice.on_end(None)
    notice.on_end(None)  # an unmatched end is ignored
    assert out.getvalue() == ""


def test_announce_compiles_is_shared_and_removed_by_the_last_user():
    assert active_notice() is None
    with announce_compiles(io.StringIO()) as outer:
        with announce_compiles() as inner:
            assert inner is outer is active_notice()
        assert active_notice() is outer
        assert outer in event._registered.get("numba:compile", [])
    assert active_notice() is None
    assert outer not in event._registered.get("numba:compile", [])
    with announce_compiles(enabled=False) as none:
        assert none is None and active_notice() is None


def test_a_real_compile_in_another_thread_is_seen():
    @njit
    def fresh_function_for_this_test(x):
        return x + 1

    out = io.StringIO()
    with announce_compiles(out) as notice:
        notice.delay_s = 0.0
        seen = []

        def compile_it():
            fresh_function_for_this_test(1)
            seen.append(notice.count)

        t = threading.Thread(target=compile_it)
        t.start()
        t.join()
        time.sleep(0.05)
    assert seen and seen[0] >= 1
    assert not notice.compiling


def test_run_line_defers_to_the_notice_while_compiling():
    p = RunProgress("fig7-gps", 1000, 10.0, stream=io.StringIO(), counter=np.zeros(2, np.int64))
    assert p._line() == "fig7-gps: starting"
    with announce_compiles(io.StringIO()) as notice:
        notice.on_start(_event("run_kernel"))
        assert p._line() is None  # the notice says it
        notice.on_end(None)
        assert p._line() == "fig7-gps: starting"
    p.counter[0] = 500  # flying: the usual line
    assert p._line() == "fig7-gps:  50% (t = 5/10 s)"


def test_run_progress_installs_a_notice_for_its_run_and_removes_it():
    p = RunProgress("x", 10, 1.0, delay_s=60.0, stream=io.StringIO())
    with p:
        assert active_notice() is not None
    assert active_notice() is None


def test_campaign_warm_up_says_how_far_it_is():
    """A campaign's workers compile in their own processes: the client says every 15 s how
    many are warm instead of waiting silently (issue 26)."""
    from quadnav.campaigns import engine

    class Future:
        def __init__(self, polls):
            self.polls = polls  # done after this many looks

        def done(self):
            self.polls -= 1
            return self.polls < 0

    class Client:
        def gather(self, futures):
            assert all(f.done() for f in futures)
            return ["info"] * len(futures)

    said = []
    futures = [Future(0), Future(40)]
    got = engine._gather_saying(Client(), futures, said.append, every_s=0.05, poll_s=0.01)
    assert got == ["info"] * 2
    assert said, "nothing said while a worker was not ready"
    assert said[0].startswith("... 1/2 workers ready after ") and "compiles" in said[0]


def test_a_function_compiled_without_the_cache_is_not_said_to_be_cached():
    """A registered estimator's driver is compiled in each process that flies it (its
    constants are the user's type): the notice does not promise a cache it will not use."""

    def driver():
        pass

    for cache, when in ((False, "in this process"), (True, "once on this machine, then cached")):
        out = io.StringIO()
        notice = CompileNotice(out, delay_s=0.0)
        notice.on_start(SimpleNamespace(data={"dispatcher": njit(cache=cache)(driver)}))
        notice.poll()
        notice.on_end(None)
        assert out.getvalue().splitlines()[0] == f"quadnav: compiling driver ({when}) ..."
