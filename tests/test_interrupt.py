"""Issue 11: Ctrl-C during a long ``quadnav run`` stops the compiled loop within moments (a stop
flag checked at the progress interval), prints one line, exits 130 and writes nothing."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from quadnav.progress import StopOnInterrupt

LONG = 'name = "long"\n[physics]\nduration_s = 15000.0\n[gps.denial]\nduration_s = 0.0\n'


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a child process")
def test_ctrl_c_stops_a_long_run_at_once_and_writes_nothing(tmp_path):
    scenario = tmp_path / "long.toml"
    scenario.write_text(LONG)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "quadnav", "run", str(scenario), "--out", str(out)]
    args += ["--no-plots", "--no-report", "--timeseries", "none", "--log-rate", "1"]
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    lines: list[str] = []
    flying = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line.rstrip("\n"))
            if "%" in line:  # a progress line: compiled (or loaded) and flying
                flying.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert flying.wait(600), f"the run never showed progress: {lines}"
        assert proc.poll() is None, "the run ended before it could be interrupted"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(5)
    assert code == 130
    assert elapsed < 5.0, f"took {elapsed:.1f} s to stop (the 15,000 s flight takes ~20 s)"
    text = "\n".join(lines)
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
    progress = [ln for ln in lines if ln.startswith("long: ")]
    others = [ln for ln in lines if not ln.startswith("long: ")]
    assert others == ["quadnav: interrupted; no output folder was changed"], lines
    assert not any("done in" in ln for ln in progress)  # not reported as finished
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))
    assert proc.stdout.read() == ""  # no metrics printed


def test_sigint_raises_the_stop_flag_and_python_still_sees_the_interrupt():
    flag = np.zeros(2, dtype=np.int64)
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), StopOnInterrupt(flag):
        signal.raise_signal(signal.SIGINT)
    assert flag[1] == 1
    assert signal.getsignal(signal.SIGINT) is before
    assert signal.set_wakeup_fd(-1) == -1  # the wake-up descriptor was given back


# ============================================================================================
# Issue 27, class 9: Ctrl-C within half a second everywhere, exit 130, --out as it was. The
# timing bounds here are loose (a loaded two-core machine); the figures measured are in the
# report of the change.


def test_sigint_stops_runs_in_every_thread_and_runs_that_start_after_it():
    """reproduce's Table 2 flies on a thread per core, where StopOnInterrupt did nothing: the
    main thread's Ctrl-C then waited for every thread's flight to end."""
    from quadnav.interrupts import stop_on_interrupt, watch_interrupts

    running, later = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    entered, release = threading.Event(), threading.Event()

    def fly(flag):
        with StopOnInterrupt(flag):
            entered.set()
            release.wait(10)

    thread = threading.Thread(target=fly, args=(running,))
    with pytest.raises(KeyboardInterrupt), watch_interrupts():
        thread.start()
        assert entered.wait(10)
        signal.raise_signal(signal.SIGINT)
    deadline = time.monotonic() + 5
    while running[1] == 0 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert running[1] == 1  # the other thread's run was told to stop
    release.set()
    thread.join(10)
    with pytest.raises(KeyboardInterrupt), watch_interrupts():
        signal.raise_signal(signal.SIGINT)
        with stop_on_interrupt(later):  # a queued run starting after the Ctrl-C
            assert later[1] == 1
    assert signal.set_wakeup_fd(-1) == -1
