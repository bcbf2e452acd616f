"""The result of a replay, and the front door: :func:`replay`.

A :class:`ReplayResult` carries the log, the options and every strategy's estimate on one
time grid, and gives the metrics (:mod:`.metrics`), the time series as named columns or a
data frame, figures and the HTML review, and ``save`` of all of them into a folder, as
:class:`quadnav.SimulationResult` does for a simulated flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..logs.flightlog import FlightLog
from .engine import Prepared, ReplayOptions, StrategyTrack, prepare, run_strategy
from .events import events_summary
from .metrics import reference_at, strategy_metrics
from .sweep import SweepResult, run_sweep

TIMESERIES_FORMATS = ("parquet", "csv", "none")


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """A log replayed through one or more estimation strategies.

    Attributes
    ----------
    log : FlightLog
    prepared : Prepared
        The filters' inputs (:class:`quadnav.playback.inputs.FilterInputs`), the IMU's noise
        figures with their sources, the start.
    tracks : dict of str to StrategyTrack
        Each strategy's estimate on the grid ``time_s``.
    sweep : SweepResult or None
        The denial sweep, when one was asked for.
    """

    log: FlightLog
    prepared: Prepared
    tracks: dict[str, StrategyTrack]
    sweep: SweepResult | None = None

    @property
    def options(self) -> ReplayOptions:
        return self.prepared.opts

    @property
    def time_s(self) -> np.ndarray:
        return self.prepared.inputs.time_s

    def reference(self) -> tuple[np.ndarray, str]:
        """The reference position on the grid (N, 3) [m, ENU] and its name ("RTK", "GNSS")."""
        pos, _, name = reference_at(self.prepared, self.time_s)
        return pos, name

    def metrics(self) -> dict[str, Any]:
        """Everything measured (JSON-able): per strategy, :func:`strategy_metrics`; the log's
        summary; the noise figures and where each came from; the GNSS model; the events
        (:func:`quadnav.playback.events.events_summary`); the sweep."""
        pr = self.prepared
        inp = pr.inputs
        out: dict[str, Any] = {
            "log": self.log.summary(),
            "replay": {
                "start_s": inp.t0_s,
                "end_s": float(inp.time_s[-1]),
                "rate_hz": 1.0 / inp.dt_s,
                "deny": [list(w) for w in self.options.deny],
                "reference": reference_at(pr, inp.time_s[:1])[2],
                "gnss_noise": inp.gnss_noise_used,
                "gnss_delay_s": self.log.gnss_delay_s,
                "gnss_synthetic": inp.synthetic,
            },
            "imu_noise": pr.noise.summary(),
            "strategies": {s: strategy_metrics(pr, tr) for s, tr in self.tracks.items()},
            "events": events_summary(pr, self.tracks),
        }
        sim_keys = ("quadnav_sensor_combined", "quadnav_vehicle_gps_position")
        meta = self.log.metadata
        simulated = {k[len("quadnav_") :]: meta[k] for k in sim_keys if k in meta}
        if simulated:  # a quadnav-written ULog says what its sensor topics hold
            out["replay"]["simulated_sensors"] = simulated
        if inp.synthetic:
            o = self.options
            out["replay"]["synthetic_fixes"] = {
                "rate_hz": o.fix_rate_hz,
                "std_h_m": o.fix_std_h_m,
                "std_v_m": o.fix_std_v_m,
                "seed": o.seed,
            }
        if self.sweep is not None:
            out["sweep"] = {
                "lengths_s": list(self.sweep.lengths_s),
                "starts_s": list(self.sweep.starts_s),
                "runs_per_s": self.sweep.runs_per_s,
                "seconds": self.sweep.seconds,
                "summary": self.sweep.summary(),
            }
        return out

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns on the grid (units in the names): the reference, the
        autopilot's estimate, and per strategy its position, velocity, attitude, standard
        deviations, biases, validity, mode and status bits
        (:data:`quadnav.navigation.fused.STATUS_BITS`); ``denied`` marks the denials."""
        from .engine import deny_mask

        t = self.time_s
        cols: dict[str, np.ndarray] = {"time_s": t}
        cols["denied"] = deny_mask(t, self.options.deny)
        ref, name = self.reference()
        for j, ax in enumerate("xyz"):
            cols[f"ref_{ax}_m"] = ref[:, j]
        est = self.log.estimate
        if est is not None:
            for j, ax in enumerate("xyz"):
                ok = np.isfinite(est.pos_world_m[:, j])
                cols[f"autopilot_{ax}_m"] = (
                    np.interp(t, est.time_s[ok], est.pos_world_m[ok, j], left=np.nan, right=np.nan)
                    if ok.any()
                    else np.full(t.size, np.nan)
                )
        for s, tr in self.tracks.items():
            p = s.replace("-", "_")
            for j, ax in enumerate("xyz"):
                cols[f"{p}_{ax}_m"] = tr.pos[:, j]
                cols[f"{p}_v{ax}_mps"] = tr.vel[:, j]
                cols[f"{p}_sd_{ax}_m"] = np.sqrt(np.maximum(tr.pos_cov[:, j, j], 0.0))
            for j, ang in enumerate(("roll", "pitch", "yaw")):
                e = tr.euler[:, j]
                cols[f"{p}_{ang}_rad"] = np.mod(e + math.pi, 2 * math.pi) - math.pi
                cols[f"{p}_sd_{ang}_rad"] = tr.euler_std[:, j]
            for j, ax in enumerate("xyz"):
                cols[f"{p}_accel_bias_{ax}_mps2"] = tr.accel_bias[:, j]
                cols[f"{p}_gyro_bias_{ax}_radps"] = tr.gyro_bias[:, j]
            cols[f"{p}_position_valid"] = tr.position_valid
            cols[f"{p}_mode"] = tr.mode
            cols[f"{p}_status"] = tr.status
        return cols

    def fix_columns(self) -> dict[str, np.ndarray]:
        """One row per GNSS fix: its valid time, position, whether it was denied, and each
        fused strategy's NIS and degrees of freedom."""
        inp = self.prepared.inputs
        cols: dict[str, np.ndarray] = {
            "time_s": inp.fix_time_s,
            "denied": self.prepared.fix_denied,
            "satellites": inp.fix_sats,
        }
        for j, ax in enumerate("xyz"):
            cols[f"{ax}_m"] = inp.fix_pos[:, j]
            cols[f"sd_{ax}_m"] = np.sqrt(inp.fix_pcov[:, j, j])
        for s, tr in self.tracks.items():
            p = s.replace("-", "_")
            cols[f"{p}_nis"] = tr.fix_nis
            cols[f"{p}_nis_dof"] = tr.fix_dof
        return cols

    def to_dataframe(self):
        """The grid columns as a pandas DataFrame (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def plot(self, **kwargs):
        """The replay's overview figure (matplotlib), returned, not shown."""
        from .figures import overview_figure

        return overview_figure(self, **kwargs)

    def save(
        self,
        out_dir: str | Path,
        plots: bool = True,
        report: bool = True,
        timeseries: str = "parquet",
    ) -> list[Path]:
        """Write ``metrics.json``, the time series (``timeseries.parquet`` or ``.csv``, and
        ``fixes.*``), the figures and ``report.html`` into ``out_dir``; returns the paths."""
        from ..fileio import dumps_json

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        p = out / "metrics.json"
        p.write_text(dumps_json(self.metrics()) + "\n", encoding="utf-8")
        paths.append(p)
        if timeseries != "none":
            for name, cols in (("timeseries", self.columns()), ("fixes", self.fix_columns())):
                paths.append(write_table(cols, out / f"{name}.{timeseries}", timeseries))
        if plots:
            from .figures import write_figures

            paths.extend(write_figures(self, out))
        if report:
            from .report import write_report

            r = write_report(self, out / "report.html")
            if r is not None:
                paths += [r, out / "plotly.min.js"]  # the page loads the one beside it
        return paths


def write_table(cols: dict[str, np.ndarray], path: Path, fmt: str) -> Path:
    """Columns as Parquet (each at its dtype, zstd) or CSV (12 significant digits, a header
    row of the names; booleans as 0/1)."""
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(cols), path, compression="zstd", write_page_checksum=True)
        return path
    names = list(cols)
    data = np.column_stack([np.asarray(cols[k], dtype=np.float64) for k in names])
    np.savetxt(path, data, delimiter=",", fmt="%.12g", header=",".join(names), comments="")
    return path


def replay(
    log: FlightLog | str | Path,
    strategy: str | tuple[str, ...] | list[str] = "fused-ekf",
    deny=(),
    sweep=None,
    sweep_starts: int | None = None,
    sweep_window=None,
    **options,
) -> ReplayResult:
    """Replay a flight log through quadnav's estimators, open loop.

    Parameters
    ----------
    log : FlightLog or path
        A log from :func:`quadnav.read_log`, or its path.
    strategy : str or sequence of str
        ``"fused-ekf"``, ``"fused-ukf"``, ``"paper-switching"``, or several.
    deny : sequence of (start_s, duration_s)
        GNSS denials on the log's clock [s].
    sweep : sequence of float, optional
        Denial lengths [s] of a drift sweep (:mod:`quadnav.playback.sweep`) at ``sweep_starts``
        start times (default 25) spread over ``sweep_window`` ((first, last) start [s]).
    **options
        Fields of :class:`~quadnav.playback.engine.ReplayOptions` (``rate_hz``, ``imu_noise``,
        ``gnss``, ``fix_rate_hz``, ...).

    Returns
    -------
    ReplayResult
    """
    if not isinstance(log, FlightLog):
        from ..logs import read_log

        log = read_log(log)
    strategies = (strategy,) if isinstance(strategy, str) else tuple(strategy)
    opts = ReplayOptions(strategies=strategies, deny=tuple(tuple(w) for w in deny), **options)
    pr = prepare(log, opts)
    tracks = {s: run_strategy(pr, s) for s in strategies}
    sw = None
    if sweep:
        from .sweep import DEFAULT_STARTS

        sw = run_sweep(pr, sweep, sweep_starts or DEFAULT_STARTS, sweep_window)
    return ReplayResult(pr.log, pr, tracks, sw)
