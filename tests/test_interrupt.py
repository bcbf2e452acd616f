"""Issue 11: Ctrl-C during a long ``quadnav run`` stops the compiled loop within moments (a stop
flag checked at the progress interval), prints one line, exits 130 and writes nothing."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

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


STUCK_IN_C = """
import hashlib, importlib, sys
cli = importlib.import_module("quadnav.cli.main")

def stuck(args):  # a command whose main thread is in C code for seconds, as LLVM compiling is
    with cli._staged(args, "run") as tmp:
        (tmp / "metrics.json").write_text("{}")
        print("working", file=sys.stderr, flush=True)
        hashlib.pbkdf2_hmac("sha256", b"p", b"s", 5_000_000)  # seconds, no signal check in there
    return 0

cli.cmd_run = stuck
sys.argv = ["quadnav", "run", "fig7-gps", "-o", sys.argv[1]]
sys.exit(cli.main())
"""


def _interrupt_when(proc, ready: Callable[[], bool], timeout_s: float = 300) -> float:
    """SIGINT to ``proc``'s process group (as a terminal sends it) once ``ready()``; the time
    it took to end [s] (inf if it did not within 30 s: then it is killed)."""
    deadline = time.monotonic() + timeout_s
    while not ready():
        assert proc.poll() is None, f"ended before it could be interrupted: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "never got to the point to interrupt"
        time.sleep(0.01)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return math.inf
    return time.monotonic() - t0


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a process group")
def test_ctrl_c_ends_a_command_stuck_in_c_code_at_once_leaving_out_as_it_was(tmp_path):
    """A main thread in C code (LLVM compiling a loop: 11 s once) ran Python's handler only
    when the code returned; the deadline ends the process after GRACE_S, the staging folder
    removed, the earlier output in place."""
    from quadnav.cli.output import OutputFolder

    out = tmp_path / "out"
    with OutputFolder(out, "run") as tmp:
        (tmp / "metrics.json").write_text("earlier")
    before = sorted((p.name, p.read_bytes()) for p in out.iterdir())
    proc = subprocess.Popen(
        [sys.executable, "-c", STUCK_IN_C, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    first = []
    elapsed = _interrupt_when(proc, lambda: first.append(proc.stderr.readline()) or True)
    err = first[0] + proc.stderr.read()
    assert first == ["working\n"], err
    assert proc.returncode == 130 and elapsed < 2.0, (proc.returncode, elapsed, err)
    assert err.splitlines()[1:] == ["quadnav: interrupted; no output folder was changed"], err
    assert sorted((p.name, p.read_bytes()) for p in out.iterdir()) == before
    assert not list(tmp_path.glob(".quadnav-*"))


CLI_COMMANDS = {
    "compare": ["compare", "fig9-multimode", "--seeds", "30", "--no-report"],
    "consistency": ["consistency", "fig9-multimode", "--seeds", "40", "--no-plots"],
    "reproduce paper": ["reproduce", "--only", "paper", "--no-plots", "--no-report"],
    "reproduce table2": ["reproduce", "--only", "table2", "--no-plots"],
}


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a process group")
@pytest.mark.parametrize("command", list(CLI_COMMANDS))
def test_ctrl_c_stops_every_command_at_once_leaving_out_as_it_was(command, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadnav", *CLI_COMMANDS[command], "-o", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    # flying: a second after the staging folder appeared
    seen: list[float] = []

    def flying() -> bool:
        if not seen and list(tmp_path.glob(f".quadnav-{proc.pid}-*")):
            seen.append(time.monotonic())
        return bool(seen) and time.monotonic() - seen[0] > 1.0

    elapsed = _interrupt_when(proc, flying)
    err = proc.stderr.read()
    assert proc.returncode == 130 and elapsed < 2.0, (proc.returncode, elapsed, err)
    assert err.splitlines()[-1] == "quadnav: interrupted; no output folder was changed", err
    assert "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a process group")
@pytest.mark.parametrize("when", ["while the cluster starts", "while it runs"])
def test_ctrl_c_stops_a_campaign_at_once(when, tmp_path):
    """SIGINT was ignored while the local cluster started (seconds: the Ctrl-C was lost and
    the campaign ran on), and closing the cluster afterwards took 2-5 s."""
    out = tmp_path / "camp"
    cmd = [sys.executable, "-m", "quadnav", "campaign", "outage-duration", "-o", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    if when == "while the cluster starts":
        ready = (out / "manifest.json").is_file
    else:
        ready = lambda: bool(list((out / "runs").glob("part-*.parquet")))  # noqa: E731
    elapsed = _interrupt_when(proc, ready)
    err = proc.stderr.read()
    assert proc.returncode == 130 and elapsed < 2.0, (proc.returncode, elapsed, err)
    assert len(err.strip().splitlines()) == 1 and "the same command resumes" in err, err
    if when == "while the cluster starts":
        assert not out.exists()  # no batch was written: nothing left
    else:
        assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"


@pytest.mark.parametrize("timeseries", ["csv", "parquet"])
def test_a_run_stopped_before_its_first_tick_has_metrics_and_saves_what_loads_back(
    monkeypatch, tmp_path, timeseries
):
    """A Ctrl-C that reaches a run as it starts (a queued run of `reproduce`: a run that
    starts after the interrupt is stopped at once) leaves no logged row. Its metrics are
    NaN where undefined, not an IndexError that turned the interrupt into a traceback; it
    saves without a figure, and what it saves loads back."""
    import quadnav
    from quadnav.analysis.saved import load_run
    from quadnav.sim import loop

    fresh = loop.make_clock

    def stopped():
        clock = fresh()
        clock[loop.CLOCK_STOP] = 1
        return clock

    monkeypatch.setattr(loop, "make_clock", stopped)
    res = quadnav.simulate(quadnav.load_scenario("fig7-gps", {"physics.duration_s": 5.0}), 0)
    assert res.end_reason == "interrupted" and res.time.size == 0
    m = res.metrics()
    assert math.isnan(m["final_distance_to_start_m"]) and m["flight_time_s"] == 0.0
    written = {p.name for p in res.save(tmp_path, timeseries=timeseries)}
    assert "flight.png" not in written and "metrics.json" in written
    back = load_run(tmp_path)
    assert back.end_reason == "interrupted" and back.time.size == 0
