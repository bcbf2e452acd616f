"""The campaign engine: batches of runs on a Dask cluster, written as they finish.

With no scheduler address a :class:`distributed.LocalCluster` is started on loopback with one
single-threaded worker process per core (``workers`` to choose); with an address such as
``tls://host:8786`` (or plain ``tcp://``) the runs go to an existing cluster. A ``tls://``
connection uses a :class:`distributed.security.Security` (:func:`tls_security` builds one from
certificate files, or Dask's own ``distributed.comm.tls.*`` configuration is used); a plain
``tcp://`` address that is not on loopback gets one warning line, since anyone who can reach
such a scheduler runs code on its workers. Each worker first flies a one-second
warm-up run so the compiled kernel is loaded (from Numba's cache, or compiled) before the clock
of the campaign starts; that time is reported separately.

Runs are grouped into batches of consecutive indices (one Dask task each) sized so that a task
takes a few seconds, while leaving at least four tasks per worker thread for load balance; the
last batches shrink (guided self-scheduling: never more than a share of what is left for each
thread), so the workers finish together instead of one idling through the other's last batch.
At most two tasks per thread are in flight; each finished batch is written as a Parquet part
before the next is sent, so an interrupted campaign loses only the batches being computed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import numbers
import os
import re
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..interrupts import at_hard_exit, ends_at_once
from .progress import CampaignProgress
from .runner import Batch, RunTask, run_batch, variant_scenarios, worker_info
from .spec import Campaign, CampaignError
from .storage import CampaignStore, rows_to_table
from .tls import SECURITY_LABELS, check_tls, is_loopback, tls_cause, tls_failure, tls_security

__all__ = [
    "CampaignRun",
    "CampaignRunError",
    "auto_batch_size",
    "connect_timeout",
    "run_campaign",
    "tls_security",
]

#: Seconds a task should take, roughly, when the batch size is chosen automatically.
TARGET_TASK_S = 4.0
#: Seconds to wait for a scheduler to answer before giving up (default of ``connect_timeout_s``).
CONNECT_TIMEOUT_S = 5.0
#: Environment variable that overrides :data:`CONNECT_TIMEOUT_S` (seconds, 0.1 to 600).
CONNECT_TIMEOUT_ENV = "QUADNAV_CONNECT_TIMEOUT_S"
#: Seconds to wait for a worker to join a scheduler that has none.
WORKER_WAIT_S = 60.0
_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class CampaignRunError(RuntimeError):
    """A run failed on a worker (a bug, not a bad input); finished batches are kept."""


@dataclass
class CampaignRun:
    """What one invocation of :func:`run_campaign` did.

    ``timing`` holds ``cluster_start_s``, ``warm_up_s`` (slowest worker), ``run_s`` (first task
    sent to last part written), ``finish_s`` (writing ``runs.parquet``), ``runs`` (computed in
    this session), ``runs_per_s`` (``runs / run_s``), ``workers`` and ``threads``,
    ``first_result_s`` (the first task's latency), ``compute_s`` (the tasks' time flying runs,
    summed) and ``busy`` (``compute_s / (threads run_s)``: how busy the run phase kept them).
    """

    out: Path
    total: int
    resumed: int
    computed: int
    complete: bool
    batch_size: int
    timing: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        t = self.timing
        if not self.computed:
            state = "complete" if self.complete else "incomplete"
            return f"{self.out}: {self.total} runs, all done before ({state}); nothing to compute"
        rate = t.get("runs_per_s", 0.0)
        head = f"{self.computed} runs in {t.get('run_s', 0.0):.1f} s ({rate:.2f} runs/s)"
        if self.resumed:
            head += f", {self.resumed} resumed"
        tail = (
            f" on {t.get('workers')} workers / {t.get('threads')} threads; cluster start "
            f"{t.get('cluster_start_s', 0.0):.1f} s, warm-up {t.get('warm_up_s', 0.0):.1f} s"
        )
        done = "wrote runs.parquet" if self.complete else "stopped early; run again to resume"
        return f"{head}{tail}; {done} in {self.out}"


def auto_batch_size(campaign: Campaign, n_todo: int, threads: int) -> int:
    """Runs per task: about :data:`TARGET_TASK_S` of work, at least 4 tasks per thread."""
    ticks = max(p.scenario.physics.duration_s * p.scenario.physics.rate_hz for p in campaign.points)
    # About 1.3 us per physics tick with the UKF (0.3 s for 220 s at 1 kHz), plus metrics.
    est_run_s = ticks * 1.5e-6 + 0.04
    by_time = max(1, int(TARGET_TASK_S / est_run_s))
    by_balance = max(1, math.ceil(n_todo / (4 * max(threads, 1))))
    return max(1, min(by_time, by_balance))


def guided_sizes(n_todo: int, size: int, threads: int) -> Iterator[int]:
    """Batch sizes for ``n_todo`` runs: ``size`` while plenty is left, then at most the
    remainder over twice the threads (Polychronopoulos & Kuck's guided self-scheduling, 1987,
    with the two tasks per thread in flight), down to single runs, so at the end a thread
    waits for a short task, not a full batch. Measured on 2 workers (fig9, 120 runs of ten per
    task, ``benchmarks/bench_campaign.py --efficiency-runs``) it is within the machine's
    scatter of fixed batches (0.87-0.89 against 0.86-0.92 of the ideal): there a full last
    batch costs little; the more threads share the end, the more it saves."""
    k = 0
    while k < n_todo:
        step = max(1, min(size, math.ceil((n_todo - k) / (2 * max(threads, 1)))))
        yield step
        k += step


def _batches(campaign: Campaign, todo: list[int], size: int, threads: int | None = None
             ) -> Iterator[Batch]:  # fmt: skip
    """The runs of ``todo`` in batches of ``size`` (shrinking at the end for ``threads``,
    :func:`guided_sizes`; fixed with ``threads=None``), made as they are sent."""
    sizes = guided_sizes(len(todo), size, threads) if threads else _fixed(len(todo), size)
    k = 0
    for step in sizes:
        idx = todo[k : k + step]
        k += step
        runs = tuple(RunTask(i, campaign.point_of(i), campaign.seed_of(i)) for i in idx)
        scenarios = {r.point: campaign.points[r.point].scenario for r in runs}
        yield Batch(
            runs, scenarios, campaign.metrics, campaign.escape_thresholds_m,
            campaign.corridor_width_m,
        )  # fmt: skip


def _fixed(n_todo: int, size: int) -> Iterator[int]:
    """``size`` runs per batch, the last one what is left."""
    for k in range(0, n_todo, size):
        yield min(size, n_todo - k)


def connect_timeout(value: Any = None) -> float:
    """Seconds to wait for a scheduler to answer: ``value`` if given, else the environment
    variable :data:`CONNECT_TIMEOUT_ENV` (``QUADNAV_CONNECT_TIMEOUT_S``) if set, else
    :data:`CONNECT_TIMEOUT_S`; from 0.1 to 600 s."""
    where = "connect_timeout_s"
    if value is None:
        text = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
        if not text:
            return CONNECT_TIMEOUT_S
        where = CONNECT_TIMEOUT_ENV
        try:
            value = float(text)
        except ValueError:
            value = text
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not 0.1 <= float(value) <= 600.0
    ):
        raise CampaignError(where, f"must be a number of seconds from 0.1 to 600, got {value!r}")
    return float(value)


def _parse_address(scheduler: Any) -> tuple[str, str, str]:
    """``(address, scheme, host)`` of a scheduler address; a bare ``host:port`` is tcp://."""
    text = scheduler if isinstance(scheduler, str) else repr(scheduler)
    address = text if "://" in text else f"tcp://{text}"
    m = _ADDRESS.match(address)
    if not isinstance(scheduler, str) or m is None or not 1 <= int(m.group(3)) <= 65535:
        raise CampaignError(
            "--scheduler", f"must look like tcp://host:port or tls://host:port, got {scheduler!r}"
        )
    return address, m.group(1), m.group(2)


def _remote(scheduler: Any, security: Any):
    """The scheduler's full address and the Security to reach it with (None for tcp://);
    everything checked before the output folder is touched."""
    address, scheme, host = _parse_address(scheduler)
    if scheme == "tcp":
        if security is not None:
            raise CampaignError(
                "--scheduler",
                f"{address} is plain tcp:// but TLS settings were given; use "
                f"tls://{address.removeprefix('tcp://')}",
            )
        if not is_loopback(host):
            print(
                f"quadnav: warning: {address} is plain tcp:// (neither encrypted nor "
                "authenticated) and not on loopback: anyone who can reach that scheduler can "
                "run code on its workers; use tls:// with --tls-ca-file, --tls-cert, --tls-key",
                file=sys.stderr,
            )
        return address, None
    if security is None:
        return address, tls_security()
    from distributed.security import Security

    if not isinstance(security, Security):
        raise CampaignError(
            "security",
            f"must be a distributed.security.Security (see tls_security), "
            f"got {type(security).__name__}",
        )
    check_tls(security, SECURITY_LABELS)
    return address, security


def _connect(scheduler: str | None, workers: int | None, security=None, timeout_s=None):
    """A Dask client, and the LocalCluster it owns (None for an existing cluster).

    ``scheduler`` and ``security`` are as :func:`_remote` returned them."""
    from distributed import Client

    if scheduler is None:
        n = workers or os.cpu_count() or 1
        with _workers_ignoring_sigint():  # Ctrl-C reaches only the client, which stops them
            cluster = _local_cluster(n)
        try:
            return Client(cluster, set_as_default=False), cluster
        except BaseException:
            cluster.close()
            raise
    return _connect_remote(scheduler, security, timeout_s or CONNECT_TIMEOUT_S)


def _start(bar: CampaignProgress, scheduler, workers, security, timeout_s):
    """:func:`_connect`, saying on the progress stream what it starts and when it is ready:
    a local cluster takes seconds to start (tens on a loaded machine), during which nothing
    else would show."""
    t0 = time.perf_counter()
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        bar.note(f"starting a local cluster of {n} worker{'s' if n != 1 else ''} ...")
    client, cluster = _connect(scheduler, workers, security, timeout_s)
    # A remote scheduler says nothing before it answers: a failed connection stays one line.
    what = "cluster ready" if scheduler is None else f"connected to {scheduler}"
    bar.note(f"{what} in {time.perf_counter() - t0:.1f} s")
    return client, cluster


@contextlib.contextmanager
def _workers_ignoring_sigint():
    """Start the local cluster's worker processes so that they never act on SIGINT, while this
    process goes on hearing it.

    An ignored signal stays ignored in a child, so SIGINT used to be ignored here while the
    cluster started: seconds in which a Ctrl-C was lost and the campaign ran on. Now the
    workers are forked from a fork server (multiprocessing's ``forkserver``) started while
    this thread *blocks* SIGINT: the server and every worker forked from it keep it blocked,
    and a Ctrl-C arriving in those few milliseconds is delivered here once it is unblocked,
    not lost. Where there is no fork server (Windows), the whole start is as before."""
    import multiprocessing
    import multiprocessing.forkserver
    import multiprocessing.resource_tracker

    if "forkserver" not in multiprocessing.get_all_start_methods() or not hasattr(
        signal, "pthread_sigmask"
    ):  # pragma: no cover
        with _sigint_ignored():
            yield
        return
    import dask
    from distributed.utils import get_mp_context

    # After a Ctrl-C the command line ends the process at once (quadnav.cli.interrupt); the
    # resource tracker then removes the cluster's semaphores, as it should, but warns about
    # each "leak" on the user's screen. It takes its warning filters from these options.
    quiet = "ignore::UserWarning:multiprocessing.resource_tracker"
    if quiet not in sys.warnoptions:
        sys.warnoptions.append(quiet)
    config = dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
    try:
        get_mp_context()  # sets the server's preload and imports it, before the window below
        # the tracker first: starting, it blocks and then unblocks SIGINT in this thread
        multiprocessing.resource_tracker.ensure_running()
        before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            multiprocessing.forkserver.ensure_running()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, before)
        yield
    except KeyboardInterrupt:
        # kept: the cluster's own thread may still be starting workers, which must not be
        # spawned the default way (they would not block SIGINT, and would report the end
        # of this process, seconds later, with a traceback)
        raise
    except BaseException:
        config.__exit__(None, None, None)
        raise
    else:
        config.__exit__(None, None, None)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while worker processes start (an ignored signal stays ignored in a child,
    and Python keeps it so), then the caller's handler back."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _local_cluster(n: int):
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        # No dashboard, but the scheduler still serves /health: on loopback, any free port
        # (by default it would try 8787 and warn when another cluster holds it).
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    )


def _connect_remote(address: str, security, timeout_s: float):
    from distributed import Client

    # Dask's own time-out does not cover a listener that accepts and never answers (it waited
    # forever) or one that answers with other bytes: connect in a thread, bounded here, with
    # a little slack so that Dask's own error (a refused connection) arrives first.
    outcome: dict[str, Any] = {}

    def connect() -> None:
        try:
            outcome["client"] = Client(
                address, timeout=f"{timeout_s}s", security=security, set_as_default=False
            )
        except BaseException as err:  # reported below, in the caller's thread
            outcome["error"] = err

    thread = threading.Thread(target=connect, name="quadnav-connect", daemon=True)
    thread.start()
    thread.join(timeout_s + min(3.0, 1.0 + timeout_s))
    if thread.is_alive():
        _quiet_abandoned_clients()
        raise CampaignError(
            "--scheduler",
            f"{address} accepted the connection but did not answer as a Dask scheduler within "
            f"{timeout_s:g} s; check the address",
        )
    err = outcome.get("error")
    if err is not None:
        _quiet_abandoned_clients()
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        tls_error = tls_cause(err)
        if address.startswith("tls://") and tls_error is not None:
            raise CampaignError("--scheduler", tls_failure(address, tls_error)) from None
        if isinstance(err, (OSError, TimeoutError)):
            what = f"cannot reach a Dask scheduler at {address} within {timeout_s:g} s"
            if "ConnectionResetError" in reason:  # e.g. a TLS scheduler hanging up on tcp://
                what += "; if that scheduler uses TLS, use tls://"
        else:  # e.g. a server speaking another protocol
            what = f"{address} does not answer as a Dask scheduler ({type(err).__name__})"
            if address.startswith("tls://"):
                what += "; is it a TLS scheduler?"
        raise CampaignError("--scheduler", f"{what} ({reason[:120]})") from None
    return outcome["client"], None


def _quiet_abandoned_clients() -> None:
    """A Client that never connected closes itself when collected and reports, as an ignored
    exception with a traceback, that the close timed out: keep that off the user's screen."""
    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        if getattr(unraisable.object, "__module__", "").startswith("distributed"):
            return
        previous(unraisable)

    sys.unraisablehook = hook


#: While the workers warm up, a line this often [s]: on a fresh machine they compile the
#: campaign's loop variants for minutes.
WARM_NOTE_EVERY_S = 15.0


def _gather_saying(
    client, futures: list, say, every_s: float = WARM_NOTE_EVERY_S, poll_s: float = 0.1
) -> list:
    """``client.gather(futures)``, saying every ``every_s`` how many are done (``say``: one
    line of text). Polled, not ``distributed.wait``: that looks for a default client, and
    the campaign's is not one (it would be every later ``dask`` call's)."""
    t0 = last = time.perf_counter()
    while not all(f.done() for f in futures):
        time.sleep(poll_s)
        now = time.perf_counter()
        if now - last >= every_s:
            last = now
            done = sum(f.done() for f in futures)
            say(
                f"... {done}/{len(futures)} workers ready after {now - t0:.0f} s "
                "(a first campaign on this machine compiles its loop variants, then caches them)"
            )
    return client.gather(futures)


def _warm_up(
    client, scheduler: str | None, campaign: Campaign, say=lambda text: None
) -> tuple[float, int, int]:
    """Warm every worker up once, for the campaign's loop variants too (one scenario of each
    kind, :func:`~quadnav.campaigns.runner.variant_scenarios`); returns (slowest warm-up [s],
    workers, threads). ``say`` is told, every :data:`WARM_NOTE_EVERY_S`, how far it is."""
    scenarios = variant_scenarios(p.scenario for p in campaign.points)
    nthreads = client.nthreads()
    if not nthreads:
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise CampaignError(
                "--scheduler", f"no worker joined {scheduler} within {WORKER_WAIT_S:g} s"
            ) from None
        nthreads = client.nthreads()
    futures = [
        client.submit(
            worker_info,
            scenarios,
            workers=[w],
            allow_other_workers=False,
            pure=False,
            key=f"quadnav-warm-up-{uuid.uuid4().hex[:12]}",
        )
        for w in nthreads
    ]
    infos = _gather_saying(client, futures, say)
    for info in infos:
        if info["version"] != __version__:
            raise CampaignError(
                "--scheduler",
                f"a worker runs quadnav {info['version']}, this client {__version__}; "
                "install the same version on every worker",
            )
    warm = max((i["warm_up_s"] for i in infos), default=0.0)
    return warm, len(nthreads), sum(nthreads.values())


def run_campaign(
    campaign: Campaign,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    batch_size: int | None = None,
    progress: bool = True,
    stream=None,
    max_batches: int | None = None,
    security=None,
    connect_timeout_s: float | None = None,
) -> CampaignRun:
    """Run the missing runs of ``campaign`` into the folder ``out``; resume what is there.

    Parameters
    ----------
    campaign : Campaign
        A validated campaign (see :func:`~quadnav.campaigns.load_campaign`).
    out : path
        Output folder, created if needed; one that holds this campaign is resumed, one that
        holds another is refused.
    workers : int, optional
        Worker processes of the local cluster (default: one per core). Not with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler: ``tls://host:port`` (encrypted and
        authenticated, see ``security``) or ``tcp://host:port`` (plain; one warning line on
        standard error when the host is not on loopback).
    batch_size : int, optional
        Runs per task (default: :func:`auto_batch_size`).
    progress : bool
        Show the progress bar on ``stream`` (default standard error).
    max_batches : int, optional
        Stop after writing this many batches, as an interruption would (for tests and
        partial runs); running again resumes.
    security : distributed.security.Security, optional
        TLS settings for a ``tls://`` scheduler (:func:`tls_security` builds and checks one
        from certificate files). Without it, a ``tls://`` address uses Dask's own configuration
        (``distributed.comm.tls.*``), and is refused with one line when that is not set.
    connect_timeout_s : float, optional
        Seconds to wait for the scheduler to answer (0.1 to 600; default: the environment
        variable ``QUADNAV_CONNECT_TIMEOUT_S`` if set, else :data:`CONNECT_TIMEOUT_S`).

    Raises
    ------
    CampaignError
        Bad options, an unusable output folder, or an unreachable scheduler (one line).
    CampaignRunError
        A run raised on a worker.
    """
    scheduler, security, timeout_s = _check_options(
        campaign, workers, scheduler, batch_size, security, connect_timeout_s
    )
    out = Path(out)
    t_start = time.perf_counter()
    with CampaignStore(out, campaign) as store:
        todo = [i for i in range(campaign.n_runs) if i not in store.done]
        resumed = campaign.n_runs - len(todo)
        if not todo:
            t0 = time.perf_counter()
            store.finish()
            return CampaignRun(
                out, campaign.n_runs, resumed, 0, True, 0, {"finish_s": time.perf_counter() - t0}
            )
        bar = CampaignProgress(
            campaign.name, campaign.n_runs, resumed, stream=stream, enabled=progress
        )
        # a Ctrl-C leaves the folder resumable, or as it was if no batch was written: also
        # when the command line ends the process at once (quadnav.cli.interrupt)
        with at_hard_exit(lambda: _interrupted(store)):
            try:
                client, cluster = _start(bar, scheduler, workers, security, timeout_s)
            except CampaignError:
                store.discard_new()  # leave no trace of a campaign that never started
                raise
            except KeyboardInterrupt:
                _interrupted(store)
                raise
            try:
                t_cluster = time.perf_counter() - t_start
                t0 = time.perf_counter()
                bar.note("warming the workers up (loading the compiled simulation) ...")
                warm, n_workers, n_threads = _warm_up(client, scheduler, campaign, bar.note)
                t_warm = time.perf_counter() - t0
                plural = "s" if n_workers != 1 else ""
                bar.note(f"{n_workers} worker{plural} ready in {t_warm:.1f} s")
                size = batch_size or auto_batch_size(campaign, len(todo), n_threads)
                t_run0 = time.perf_counter()
                bar.start()
                try:
                    computed, stopped, first_s, compute_s = _execute(
                        client, campaign, store,
                        _batches(campaign, todo, size, None if batch_size else n_threads),
                        n_threads, bar, max_batches,
                    )  # fmt: skip
                finally:
                    bar.close()
                run_s = time.perf_counter() - t_run0
            except KeyboardInterrupt:
                _interrupted(store)
                if ends_at_once():  # the cluster's workers end with this process, at once
                    client, cluster = None, None
                raise
            finally:
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
        timing = _timing(t_cluster, warm, t_warm, run_s, computed, n_workers, n_threads, size,
                         first_s, compute_s)  # fmt: skip
        complete = not stopped and len(store.done) == campaign.n_runs
        if complete:
            t0 = time.perf_counter()
            store.finish(timing)
            timing["finish_s"] = round(time.perf_counter() - t0, 3)
            store.write_manifest("complete", timing)
        else:
            store.write_manifest("running", timing)
        timing["total_s"] = round(time.perf_counter() - t_start, 3)
        return CampaignRun(out, campaign.n_runs, resumed, computed, complete, size, timing)


def _interrupted(store: CampaignStore) -> None:
    """What a Ctrl-C leaves of a campaign: nothing of a folder this run created and wrote no
    batch into; else a manifest saying ``interrupted`` (the same command resumes)."""
    if store.created and not store.done:
        store.discard_new()
    else:
        store.write_manifest("interrupted")


def _check_options(campaign, workers, scheduler, batch_size, security, connect_timeout_s):
    """:func:`run_campaign`'s options checked before anything is touched; returns the
    scheduler address and TLS settings to use and the connect time-out (``None`` without a
    scheduler)."""
    if workers is not None and scheduler is not None:
        raise CampaignError("--workers", "sizes the local cluster; not used with --scheduler")
    if workers is not None and not 1 <= workers <= 1024:
        raise CampaignError("--workers", f"must be from 1 to 1024, got {workers}")
    if batch_size is not None and not 1 <= batch_size <= 100_000:
        raise CampaignError("--batch-size", f"must be from 1 to 100000, got {batch_size}")
    # the environment variable matters only with a scheduler; a given value is always checked
    timeout_s = None
    if scheduler is not None or connect_timeout_s is not None:
        timeout_s = connect_timeout(connect_timeout_s)
    if scheduler is None:
        if security is not None:
            raise CampaignError(
                "--tls-ca-file/--tls-cert/--tls-key",
                "only with --scheduler tls://host:port (the local cluster listens on "
                "127.0.0.1 only)",
            )
        _check_memory(campaign, workers or os.cpu_count() or 1)  # one run per local worker
    else:  # address and TLS files checked before the output folder is touched
        scheduler, security = _remote(scheduler, security)
    return scheduler, security, timeout_s


def _timing(
    t_cluster, warm, t_warm, run_s, computed, n_workers, n_threads, size, first_s, compute_s
) -> dict:
    """What the manifest records of a campaign's execution [s, runs per s]. ``compute_s``:
    the worker threads' time inside their tasks, flying runs; against ``threads * run_s`` it
    says how busy the run phase kept them (the rest: scheduling, transport, waiting)."""
    busy = n_threads * run_s
    return {
        "cluster_start_s": round(t_cluster, 3),
        "warm_up_s": round(warm, 3),
        "warm_up_wall_s": round(t_warm, 3),
        "run_s": round(run_s, 3),
        "runs": computed,
        "runs_per_s": round(computed / run_s, 3) if run_s > 0 else None,
        "workers": n_workers,
        "threads": n_threads,
        "batch_size": size,
        "first_result_s": None if first_s is None else round(first_s, 3),
        "compute_s": round(compute_s, 3),
        "busy": round(compute_s / busy, 3) if busy > 0 else None,
    }


def _check_memory(campaign: Campaign, copies: int) -> None:
    """Refuse a campaign whose local workers would together need more memory than is free."""
    from ..sim.budget import check_memory, run_memory_bytes

    biggest = max(campaign.points, key=lambda p: run_memory_bytes(p.scenario, result_copy=False))
    try:
        check_memory(biggest.scenario, copies, result_copy=False)
    except CampaignError:
        raise
    except ValueError as err:  # ScenarioError from the estimate
        field = f"point {biggest.index} ({biggest.describe()})"
        raise CampaignError(field, f"{err}; or pass fewer --workers") from None


def _execute(client, campaign, store, batches, n_threads, bar, max_batches):
    """Send batches (at most two per thread in flight), write each as it finishes. Returns
    the runs computed, whether ``max_batches`` stopped it, the seconds to the first result
    (the first task's latency: its runs, transport and scheduling; None for none) and the
    seconds the tasks spent flying their runs, summed."""
    from distributed import as_completed

    schema = store.schema
    queue = iter(batches)
    running = as_completed(loop=client.loop)
    first_of: dict[str, int] = {}
    in_flight: set = set()

    def submit_next() -> None:
        b = next(queue, None)
        if b is None:
            return
        key = f"quadnav-runs-{b.runs[0].index}-{uuid.uuid4().hex[:12]}"
        fut = client.submit(run_batch, b, key=key, pure=False)
        first_of[fut.key] = b.runs[0].index
        in_flight.add(fut)
        running.add(fut)

    t0 = time.perf_counter()
    first_s = None
    for _ in range(max(2 * n_threads, 2)):
        submit_next()
    computed = 0
    written = 0
    compute_s = 0.0
    try:
        while not running.is_empty():
            ready = running.next_batch(block=False)
            if not ready:
                bar.show()
                time.sleep(0.05)
                continue
            for fut in ready:
                try:
                    result = fut.result()
                except Exception as err:
                    raise CampaignRunError(
                        f"the batch starting at run {first_of.get(fut.key)} failed: "
                        f"{type(err).__name__}: {err}"
                    ) from err
                in_flight.discard(fut)
                fut.release()
                if first_s is None:
                    first_s = time.perf_counter() - t0
                rows = result["rows"]
                compute_s += result["seconds"]
                store.write_part(rows_to_table(campaign, rows, schema))
                computed += len(rows)
                written += 1
                bar.update(len(rows))
                if max_batches is not None and written >= max_batches:
                    return computed, True, first_s, compute_s
                submit_next()
    finally:
        if in_flight:
            client.cancel(list(in_flight))
    return computed, False, first_s, compute_s
