import os

os.environ.setdefault("MPLBACKEND", "Agg")
# The suite compiles on both cores already (warm_compile.py's two groups, then the workers):
# a first compile's helper process (quadnav.sim.compiling) would only crowd them.
# tests/test_compiling.py sets it where it tests that helper.
os.environ.setdefault("QUADNAV_COMPILE_JOBS", "1")

import signal  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import pytest  # noqa: E402

import quadnav  # noqa: E402


def pytest_configure(config):
    """Ctrl-C raises KeyboardInterrupt in the suite and in the processes it starts, also when
    the suite itself was started as a background job (``pytest &`` in a script), which starts
    with SIGINT ignored, as would every process it started: the interrupt tests would then
    see nothing."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_sessionstart(session):
    """Compile the suite's loops on both cores before the first test (``warm_compile.py``);
    the controller does it once for all ``pytest-xdist`` workers. A run in one process
    (``-n 0``, e.g. one test file while developing) compiles only what its tests need."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    if not session.config.getoption("numprocesses", default=None):
        return
    here = os.path.dirname(__file__)
    groups = ("paper", "fused")
    # Before pytest captures anything: this line and the groups' own reach the terminal.
    print(
        "warm_compile: compiling or loading the suite's loops (groups paper, fused) ...",
        file=sys.stderr,
        flush=True,
    )
    procs = [
        subprocess.Popen([sys.executable, os.path.join(here, "warm_compile.py"), g]) for g in groups
    ]
    failed = [g for g, p in zip(groups, procs, strict=True) if p.wait() != 0]
    if failed:  # the tests themselves will then say what is wrong
        print(f"warm_compile: group(s) {', '.join(failed)} failed", file=sys.stderr)


@pytest.fixture
def clean_estimators():
    """Estimators a test registers (quadnav.register_estimator) are taken back after it."""
    from quadnav.navigation import registry

    before = dict(registry.ESTIMATORS), dict(registry._BY_KEY)
    yield
    registry.ESTIMATORS.clear()
    registry.ESTIMATORS.update(before[0])
    registry._BY_KEY.clear()
    registry._BY_KEY.update(before[1])


@pytest.fixture(scope="session")
def paper_results():
    """The five shipped paper scenarios, each flown once with its own seed."""
    from quadnav.cli.main import PAPER_EXPERIMENTS

    return {name: quadnav.simulate(name) for name in PAPER_EXPERIMENTS}


@contextmanager
def not_dask_listener(reply: bytes):
    """A TCP listener on loopback that accepts connections and then sends ``reply`` (nothing:
    it never answers), as a wrong ``--scheduler`` address would; yields its port."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held = []

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if reply:
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield server.getsockname()[1]
    finally:
        server.close()
        for conn in held:
            conn.close()


def stop_cluster(procs) -> None:
    """Stop a scheduler (``procs[0]``) and its workers started as subprocesses: the workers
    first (they say goodbye to a live scheduler), then the scheduler; kill what hangs."""
    for group in (procs[1:], procs[:1]):
        for p in group:
            p.terminate()
        for p in group:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
