import os

os.environ.setdefault("MPLBACKEND", "Agg")

import socket  # noqa: E402
import threading  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import pytest  # noqa: E402

import quadnav  # noqa: E402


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
