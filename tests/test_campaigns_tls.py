"""Campaigns on a cluster secured with Dask's TLS, and who may connect.

A throw-away certificate authority and certificates are made in the test with the ``openssl``
command; a scheduler and a worker listen on tls://127.0.0.1 with them. The checks of the
``--tls-*`` flags, of Dask's TLS configuration and of the plain-tcp:// warning need no cluster
and stay in the quick subset; the cluster tests are marked slow.
"""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import not_dask_listener, stop_cluster

from quadnav.campaigns import CampaignError, engine, load_campaign
from quadnav.campaigns.engine import connect_timeout, run_campaign, tls_security
from quadnav.campaigns.runner import run_batch, warm_up
from quadnav.campaigns.storage import rows_to_table
from quadnav.cli.main import main

TINY = """\
name = "tiny-tls"
scenario = "fig9-multimode"
seed = 5
seeds_per_point = 2
metrics = ["max_deviation_denial_m", "escape_time_s", "crashed"]

[overrides]
physics.duration_s = 8.0
gps.denial.start_s = 3.0
gps.denial.duration_s = 2.0
"""

#: Every certificate made here may serve a scheduler, a worker and a client.
_LEAF_EXTENSIONS = """\
basicConstraints = CA:FALSE
keyUsage = critical, digitalSignature, keyEncipherment
extendedKeyUsage = serverAuth, clientAuth
subjectAltName = IP:127.0.0.1, DNS:localhost
"""


def _openssl(folder: Path, *args: str) -> None:
    subprocess.run(
        ["openssl", *args], cwd=folder, check=True, capture_output=True, text=True, timeout=60
    )


def _make_ca(folder: Path, name: str) -> None:
    """``{name}.pem`` / ``{name}.key``: a self-signed CA certificate valid for two days."""
    _openssl(
        folder,
        *("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1"),
        *("-nodes", "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2"),
        *("-subj", f"/CN=quadnav throw-away {name}"),
        *("-addext", "basicConstraints=critical,CA:TRUE"),
        *("-addext", "keyUsage=critical,keyCertSign,cRLSign"),
    )


def _make_leaf(folder: Path, name: str, ca: str) -> None:
    """``{name}.pem`` / ``{name}.key``: a certificate signed by the CA ``ca``."""
    (folder / "leaf.ext").write_text(_LEAF_EXTENSIONS)
    _openssl(
        folder,
        *("req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1"),
        *("-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}"),
    )
    _openssl(
        folder,
        *("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key"),
        *("-set_serial", str(secrets.randbits(63)), "-days", "2", "-out", f"{name}.pem"),
        *("-extfile", "leaf.ext"),
    )


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    """CA ``ca`` with certificates ``node`` (scheduler, worker) and ``client``; an unrelated
    CA ``rogue-ca`` with the certificate ``rogue``; ``encrypted.key``, a passphrase-protected
    copy of the client's key."""
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command to make a throw-away CA and certificates")
    d = tmp_path_factory.mktemp("pki")
    _make_ca(d, "ca")
    _make_leaf(d, "node", "ca")
    _make_leaf(d, "client", "ca")
    _make_ca(d, "rogue-ca")
    _make_leaf(d, "rogue", "rogue-ca")
    _openssl(
        d,
        *("pkey", "-in", "client.key", "-aes256", "-passout", "pass:secret"),
        *("-out", "encrypted.key"),
    )
    return d


@pytest.fixture
def campaign_file(tmp_path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY, encoding="utf-8")
    return p


def _flags(pki: Path, ca: str = "ca", cert: str = "client", key: str | None = None) -> list[str]:
    key = cert if key is None else key
    return [
        *("--tls-ca-file", str(pki / f"{ca}.pem")),
        *("--tls-cert", str(pki / f"{cert}.pem")),
        *("--tls-key", str(pki / f"{key}.key")),
    ]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _quadnav_lines(err: str) -> list[str]:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    return lines


# ============================================================================================
# checks before anything is written (quick)


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing CA", "--tls-ca-file: cannot read '{pki}/nope.pem' (No such file or directory)"),
        ("CA is a folder", "--tls-ca-file: '{pki}' is a folder, not a PEM file"),
        ("CA is a device", "--tls-ca-file: '/dev/zero' is not a regular file"),
        ("key is a pipe", "--tls-key: '{tmp}/fifo' is not a regular file"),  # would block
        ("CA is not PEM", "--tls-ca-file: '{pki}/leaf.ext' holds no PEM certificate"),
        ("missing cert", "--tls-cert: cannot read '{pki}/nope.pem' (No such file or directory)"),
        ("unreadable key", "--tls-key: cannot read '{pki}/client.key' (Permission denied)"),
        ("key of another cert", "--tls-key: '{pki}/rogue.key' is not the private key of"),
        ("encrypted key", "--tls-key: the key in '{pki}/encrypted.key' is encrypted"),
        ("no key at all", "--tls-cert: '{pki}/client.pem' holds no private key"),
        ("a key that is not PEM", "--tls-key: '{pki}/client.csr' holds no PEM private key"),
        ("CA only", "--tls-cert: is needed too"),
        ("cert only", "--tls-ca-file: is needed too"),
        ("flags without tls://", "--tls-ca-file/--tls-cert/--tls-key: only with --scheduler tls"),
        ("flags without scheduler", "--tls-ca-file/--tls-cert/--tls-key: only with --scheduler"),
    ],
)
def test_bad_tls_settings_are_one_line_exit_2_and_nothing_written(
    pki, campaign_file, tmp_path, capsys, case, message
):
    if case == "unreadable key" and os.geteuid() == 0:
        pytest.skip("root reads any file")
    scheduler = ["--scheduler", f"tls://127.0.0.1:{_free_port()}"]
    flags = _flags(pki)
    ca, cert, key = (flags.index(f) + 1 for f in ("--tls-ca-file", "--tls-cert", "--tls-key"))
    if case == "missing CA":
        flags[ca] = str(pki / "nope.pem")
    elif case == "CA is a folder":
        flags[ca] = str(pki)
    elif case == "CA is a device":
        flags[ca] = "/dev/zero"
    elif case == "key is a pipe":
        os.mkfifo(tmp_path / "fifo")
        flags[key] = str(tmp_path / "fifo")
        message = message.replace("{tmp}", str(tmp_path))
    elif case == "CA is not PEM":
        flags[ca] = str(pki / "leaf.ext")
    elif case == "missing cert":
        flags[cert] = str(pki / "nope.pem")
    elif case == "unreadable key":
        locked = tmp_path / "locked"
        locked.mkdir()
        shutil.copy(pki / "client.key", locked / "client.key")
        (locked / "client.key").chmod(0)
        flags[key] = str(locked / "client.key")
        message = message.replace("{pki}", str(locked))
    elif case == "key of another cert":
        flags[key] = str(pki / "rogue.key")
    elif case == "encrypted key":
        flags[key] = str(pki / "encrypted.key")
    elif case == "no key at all":
        flags = flags[: key - 1]
    elif case == "a key that is not PEM":
        flags[key] = str(pki / "client.csr")
    elif case == "CA only":
        flags = flags[:2]
    elif case == "cert only":
        flags = flags[2:4]
    elif case == "flags without tls://":
        scheduler = ["--scheduler", f"tcp://127.0.0.1:{_free_port()}"]
    elif case == "flags without scheduler":
        scheduler = []
    out = tmp_path / "users-own"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    before = _tree(tmp_path)
    t0 = time.perf_counter()
    code = main(["campaign", str(campaign_file), "--out", str(out), *scheduler, *flags])
    elapsed = time.perf_counter() - t0
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("quadnav: error: " + message.replace("{pki}", str(pki))), lines
    assert elapsed < 5.0  # refused before any connection is tried
    assert _tree(tmp_path) == before and (out / "notes.txt").read_text() == "mine"


def test_tls_without_flags_or_dask_configuration_is_one_line(campaign_file, tmp_path, capsys):
    """tls:// without Dask's TLS settings raised TypeError (no ssl_context)."""
    import dask

    out = tmp_path / "o"
    none = {"distributed.comm.tls.ca-file": None, "distributed.comm.tls.client.cert": None}
    with dask.config.set(none):
        code = main(
            ["campaign", str(campaign_file), "--out", str(out), "--scheduler", "tls://h:8786"]
        )
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith("quadnav: error: --scheduler: a tls:// scheduler needs")
    assert "--tls-ca-file" in lines[0] and "distributed.comm.tls.ca-file" in lines[0]
    assert not out.exists()


def test_dask_configuration_files_are_checked_and_named(pki, campaign_file, tmp_path, capsys):
    import dask

    conf = {
        "distributed.comm.tls.ca-file": str(pki / "ca.pem"),
        "distributed.comm.tls.client.cert": str(pki / "client.pem"),
        "distributed.comm.tls.client.key": str(pki / "gone.key"),
    }
    with dask.config.set(conf):
        code = main(
            ["campaign", str(campaign_file), "--out", str(tmp_path / "o")]
            + ["--scheduler", "tls://127.0.0.1:8786"]
        )
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith("quadnav: error: distributed.comm.tls.client.key: cannot read")
    assert not (tmp_path / "o").exists()


def test_tls_security_requires_encryption_and_uses_only_the_given_files(pki):
    import dask

    with dask.config.set({"distributed.comm.tls.client.key": str(pki / "rogue.key")}):
        sec = tls_security(pki / "ca.pem", pki / "client.pem", pki / "client.key")
    assert sec.require_encryption is True
    assert sec.tls_ca_file == str(pki / "ca.pem")
    assert (sec.tls_client_cert, sec.tls_client_key) == (
        str(pki / "client.pem"),
        str(pki / "client.key"),
    )
    combined = pki / "client-with-key.pem"
    combined.write_text((pki / "client.pem").read_text() + (pki / "client.key").read_text())
    assert tls_security(pki / "ca.pem", combined).tls_client_key is None
    with pytest.raises(CampaignError, match="^security.tls_ca_file: is not set"):
        from distributed.security import Security

        engine._remote("tls://127.0.0.1:8786", Security(tls_client_cert=str(combined)))
    with pytest.raises(CampaignError, match="^security: must be a distributed.security"):
        engine._remote("tls://127.0.0.1:8786", {"ca": "x"})


def test_a_security_holding_pem_text_is_checked_too(pki):
    """Security.temporary() keeps its PEM text in memory instead of naming files."""
    from distributed.security import Security

    text = {n: (pki / n).read_text() for n in ("ca.pem", "client.pem", "client.key")}
    sec = Security(
        require_encryption=True,
        tls_ca_file=text["ca.pem"],
        tls_client_cert=text["client.pem"],
        tls_client_key=text["client.key"],
    )
    assert engine._remote("tls://127.0.0.1:8786", sec) == ("tls://127.0.0.1:8786", sec)
    sec.tls_client_key = (pki / "encrypted.key").read_text()
    with pytest.raises(CampaignError, match="^security.tls_client_key: the key in the PEM text"):
        engine._remote("tls://127.0.0.1:8786", sec)


def test_security_needs_a_tls_scheduler(pki, campaign_file, tmp_path):
    sec = tls_security(pki / "ca.pem", pki / "client.pem", pki / "client.key")
    c = load_campaign(campaign_file)
    with pytest.raises(CampaignError, match="only with --scheduler tls://"):
        run_campaign(c, tmp_path / "a", security=sec)
    with pytest.raises(CampaignError, match="plain tcp:// but TLS settings were given"):
        run_campaign(c, tmp_path / "b", scheduler="tcp://127.0.0.1:8786", security=sec)
    assert not any(tmp_path.glob("[ab]"))


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.4.5.6", True),
        ("[::1]", True),
        ("localhost", True),
        ("LocalHost", True),
        ("10.0.0.7", False),
        ("0.0.0.0", False),
        ("192.168.1.20", False),
        ("[2001:db8::1]", False),
        ("cluster.example.org", False),
    ],
)
def test_plain_tcp_off_loopback_gets_one_warning_line(host, loopback, capsys):
    address, security = engine._remote(f"tcp://{host}:8786", None)
    assert (address, security) == (f"tcp://{host}:8786", None)
    err = capsys.readouterr().err
    if loopback:
        assert err == ""
    else:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"quadnav: warning: tcp://{host}:8786 ")
        assert "anyone who can reach that scheduler can run code" in lines[0]
        assert "tls://" in lines[0]


def test_the_warning_comes_before_the_connection_error(campaign_file, tmp_path, capsys):
    """The bare host:port form is tcp:// too; a failing connection still ends in one line."""
    c = load_campaign(campaign_file)
    with pytest.raises(CampaignError, match="^--scheduler: "):
        run_campaign(c, tmp_path / "o", scheduler="192.0.2.1:8786", connect_timeout_s=0.5)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("quadnav: warning: tcp://192.0.2.1:8786 ")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("reply", [b"", b"\xff" * 64], ids=["never answers", "other bytes"])
def test_tls_to_a_listener_that_is_not_dask_is_one_line(
    pki, campaign_file, tmp_path, capsys, monkeypatch, reply
):
    monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, "1")
    out = tmp_path / "mine"
    out.mkdir()
    args = ["campaign", str(campaign_file), "--out", str(out), "--no-progress"]
    with not_dask_listener(reply) as port:
        args += ["--scheduler", f"tls://127.0.0.1:{port}", *_flags(pki)]
        t0 = time.perf_counter()
        code = main(args)
        elapsed = time.perf_counter() - t0
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("quadnav: error: --scheduler:")
    assert elapsed < 1 + 2 + 3  # the time-out, the engine's slack, a margin
    assert out.is_dir() and not any(out.iterdir())


def test_connect_timeout_parameter_and_environment_variable(monkeypatch):
    monkeypatch.delenv(engine.CONNECT_TIMEOUT_ENV, raising=False)
    assert connect_timeout() == engine.CONNECT_TIMEOUT_S == 5.0
    assert connect_timeout(1) == 1.0
    monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, " 2.5 ")
    assert connect_timeout() == 2.5
    assert connect_timeout(0.7) == 0.7  # the parameter wins
    for bad in ("abc", "0", "-1", "nan", "inf", "601"):
        monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, bad)
        with pytest.raises(CampaignError, match=f"^{engine.CONNECT_TIMEOUT_ENV}: must be a num"):
            connect_timeout()
    for bad in (0.0, -3, float("nan"), True, "5"):
        with pytest.raises(CampaignError, match="^connect_timeout_s: must be a number"):
            connect_timeout(bad)


def test_a_bad_timeout_variable_is_one_line_exit_2(campaign_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, "soon")
    code = main(
        ["campaign", str(campaign_file), "--out", str(tmp_path / "o")]
        + ["--scheduler", f"tcp://127.0.0.1:{_free_port()}"]
    )
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and lines == [
        f"quadnav: error: {engine.CONNECT_TIMEOUT_ENV}: must be a number of seconds from 0.1 to "
        "600, got 'soon'"
    ]
    assert not (tmp_path / "o").exists()


# ============================================================================================
# a real cluster on tls://127.0.0.1 (slow)


@pytest.fixture(scope="module")
def tls_cluster(pki):
    """A scheduler and one single-threaded worker on tls://127.0.0.1, with the CA ``ca``."""
    from distributed import Client

    warm_up()  # compile (or load) the kernel once, so the worker finds it in Numba's cache
    port = _free_port()
    addr = f"tls://127.0.0.1:{port}"
    node = [
        *("--tls-ca-file", str(pki / "ca.pem")),
        *("--tls-cert", str(pki / "node.pem")),
        *("--tls-key", str(pki / "node.key")),
    ]
    common = dict(start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--protocol", "tls"]
            + ["--host", "127.0.0.1", "--port", str(port), "--no-dashboard", *node],
            **common,
        )
    ]
    try:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", addr, "--nthreads", "1", "--no-nanny"]
                + ["--host", "127.0.0.1", "--no-dashboard", "--name", "w0", *node],
                **common,
            )
        )
        sec = tls_security(pki / "ca.pem", pki / "client.pem", pki / "client.key")
        with Client(addr, security=sec, timeout="30s", set_as_default=False) as client:
            client.wait_for_workers(1, timeout=60)
        yield addr
    finally:
        stop_cluster(procs)


def _expected_rows(campaign_file: Path) -> str:
    """The rows of every run of the campaign, computed in this process."""
    c = load_campaign(campaign_file)
    batch = next(engine._batches(c, list(range(c.n_runs)), c.n_runs))
    return repr(rows_to_table(c, run_batch(batch)["rows"]).to_pylist())  # NaN == NaN in repr


@pytest.mark.slow
def test_campaign_over_tls_with_the_flags(tls_cluster, pki, campaign_file, tmp_path, capsys):
    out = tmp_path / "tls"
    args = ["campaign", str(campaign_file), "--out", str(out), "--scheduler", tls_cluster]
    assert main([*args, *_flags(pki), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "warning" not in captured.err and "Traceback" not in captured.err
    assert "wrote runs.parquet" in captured.out
    rows = pq.read_table(out / "runs.parquet").to_pylist()
    assert [r["index"] for r in rows] == [0, 1]
    assert repr(rows) == _expected_rows(campaign_file)


@pytest.mark.slow
def test_campaign_over_tls_from_the_api_and_from_dask_config(
    tls_cluster, pki, campaign_file, tmp_path
):
    import dask

    c = load_campaign(campaign_file)
    sec = tls_security(pki / "ca.pem", pki / "client.pem", pki / "client.key")
    # A real scheduler on a machine busy with the rest of the suite can take longer than the
    # 5 s default to answer (seen once: "did not answer ... within 5 s"); give it 30 s.
    wait = {"connect_timeout_s": 30.0}
    run = run_campaign(
        c, tmp_path / "api", scheduler=tls_cluster, security=sec, progress=False, **wait
    )
    assert run.complete and run.computed == 2
    conf = {
        "distributed.comm.tls.ca-file": str(pki / "ca.pem"),
        "distributed.comm.tls.client.cert": str(pki / "client.pem"),
        "distributed.comm.tls.client.key": str(pki / "client.key"),
    }
    with dask.config.set(conf):
        run = run_campaign(c, tmp_path / "conf", scheduler=tls_cluster, progress=False, **wait)
    assert run.complete and run.computed == 2
    api = pq.read_table(tmp_path / "api" / "runs.parquet").to_pylist()
    assert repr(api) == repr(pq.read_table(tmp_path / "conf" / "runs.parquet").to_pylist())
    assert repr(api) == _expected_rows(campaign_file)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("ca", "cert", "message"),
    [
        ("rogue-ca", "rogue", "this client does not trust the certificate of tls://"),
        ("rogue-ca", "client", "this client does not trust the certificate of tls://"),
        ("ca", "rogue", "refused this client's certificate"),
    ],
    ids=["another CA and its certificate", "another CA", "a certificate of another CA"],
)
def test_a_client_the_cluster_does_not_trust_is_one_line_exit_2(
    tls_cluster, pki, campaign_file, tmp_path, capsys, monkeypatch, ca, cert, message
):
    monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, "2")
    out = tmp_path / "users-own"
    out.mkdir()
    args = ["campaign", str(campaign_file), "--out", str(out), "--scheduler", tls_cluster]
    t0 = time.perf_counter()
    code = main([*args, *_flags(pki, ca=ca, cert=cert), "--no-progress"])
    elapsed = time.perf_counter() - t0
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("quadnav: error: --scheduler: "), lines
    assert message in lines[0] and ("--tls-cert" if ca == "ca" else "--tls-ca-file") in lines[0]
    assert elapsed < 2 + 3 + 2  # the time-out, the slack, a margin
    assert out.is_dir() and not any(out.iterdir())


@pytest.mark.slow
def test_plain_tcp_to_a_tls_scheduler_is_one_line(
    tls_cluster, campaign_file, tmp_path, capsys, monkeypatch
):
    monkeypatch.setenv(engine.CONNECT_TIMEOUT_ENV, "2")
    code = main(
        ["campaign", str(campaign_file), "--out", str(tmp_path / "o"), "--no-progress"]
        + ["--scheduler", tls_cluster.replace("tls://", "tcp://")]
    )
    lines = _quadnav_lines(capsys.readouterr().err)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("quadnav: error: --scheduler:")
    assert "if that scheduler uses TLS, use tls://" in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_embedded_local_cluster_listens_on_loopback_only():
    cluster = engine._local_cluster(1)
    try:
        cluster.wait_for_workers(1, timeout=60)
        addresses = [cluster.scheduler_address, *cluster.scheduler_info["workers"]]
        assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
        # the scheduler's HTTP server (/health; no dashboard) too
        hosts = {s.getsockname()[0] for s in cluster.scheduler.http_server._sockets.values()}
        assert hosts == {"127.0.0.1"}
    finally:
        cluster.close()
