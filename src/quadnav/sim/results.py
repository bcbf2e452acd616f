"""The result of one flight: time series, events, and the scenario and seed that produced it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..frames import STATE_NAMES
from ..navigation.modes import MODE_NAMES
from ..navigation.sources import REGISTRY as SOURCE_NAMES

if TYPE_CHECKING:  # pragma: no cover
    from .scenarios import Scenario

EVENT_CODES = {
    "mode_switch": 1,
    "covariance_repaired": 2,
    "update_skipped": 3,
    "crash": 4,
    "diverged": 5,
    "loss_of_control": 6,
    "nonfinite_state": 7,
    "estimator_diverged": 8,
    "gnss_rejected": 9,
    "position_reset": 10,
    "position_invalid": 11,
    "position_valid": 12,
    "collision": 13,
    "interrupted": 14,
    "failsafe": 15,
    "failsafe_action": 16,
    "failsafe_cleared": 17,
    "landed": 18,
    "gnss_inconsistent": 19,
    "gnss_consistent": 20,
    "raim_alarm": 21,
}
#: Codes of the measurement sources' events (:func:`quadnav.sim.stages.source_events`), from
#: here on, two per registered source in registry order: ``<source>_rejected`` (value: the
#: innovation test ratio of the first rejected sample of a run) and ``<source>_resumed`` (value:
#: how many samples in a row were rejected before this one passed).
SOURCE_EVENT_BASE = 64
for _code, _name in enumerate(SOURCE_NAMES):
    EVENT_CODES[f"{_name}_rejected"] = SOURCE_EVENT_BASE + 2 * _code
    EVENT_CODES[f"{_name}_resumed"] = SOURCE_EVENT_BASE + 2 * _code + 1
#: The sources' rejection events (``source_rejections`` in the metrics counts them).
SOURCE_REJECTION_EVENTS = tuple(f"{name}_rejected" for name in SOURCE_NAMES)
#: Events with a count column (``events_<kind>``) in campaign rows: those from before the
#: failsafes (issue 9). Later kinds are in each row's ``events`` list, so that a campaign folder
#: written before them still resumes and loads (its parts have exactly these columns).
COUNTED_EVENTS = tuple(k for k, code in EVENT_CODES.items() if code <= 14)
EVENT_NAMES = {v: k for k, v in EVENT_CODES.items()}
#: The last entry of a campaign row's ``events`` list when the run's event buffer was full: its
#: value is how many events happened beyond the ones listed (``events_dropped``).
TRUNCATED_EVENT = "events_truncated"
#: Size of the loop's per-kind event counts (``LogBuffers.ev_counts``): every code is below it.
EVENT_KINDS = 128
assert max(EVENT_CODES.values()) < EVENT_KINDS, "an event code past the per-kind counts"
#: Events that end a run early.
TERMINAL_EVENTS = (
    "crash",
    "collision",
    "diverged",
    "loss_of_control",
    "nonfinite_state",
    "estimator_diverged",
    "interrupted",
    "landed",
)


@dataclass(frozen=True)
class Event:
    """Something that happened during a run.

    ``value`` depends on the kind: the new mode index for ``mode_switch``, the impact speed
    [m/s] for ``crash``, the distance from take-off [m] for ``diverged``, the tilt [rad] for
    ``loss_of_control``; for the failsafes (:mod:`quadnav.sim.failsafe`) the trigger code of
    ``failsafe``, the action code of ``failsafe_action``, the probation served [s] of
    ``failsafe_cleared`` and the touch-down speed [m/s] of ``landed``.
    """

    time_s: float
    kind: str
    value: float

    def describe(self) -> str:
        if self.kind == "mode_switch":
            return f"t={self.time_s:8.2f} s  mode -> {MODE_NAMES[int(self.value)]}"
        if self.kind in SOURCE_REJECTION_EVENTS:
            return f"t={self.time_s:8.2f} s  {self.kind} (test ratio {self.value:.3g})"
        if self.kind.endswith("_resumed"):
            return f"t={self.time_s:8.2f} s  {self.kind} after {int(self.value)} rejected"
        if self.kind in ("failsafe", "failsafe_action"):
            from ..sim.failsafe import ACTION_NAMES, TRIGGER_NAMES

            names = TRIGGER_NAMES if self.kind == "failsafe" else ACTION_NAMES
            return f"t={self.time_s:8.2f} s  {self.kind} {names.get(int(self.value), '?')}"
        return f"t={self.time_s:8.2f} s  {self.kind} ({self.value:.3g})"


#: What :meth:`SimulationResult.save` can write the time series as.
TIMESERIES_FORMATS = ("csv", "parquet", "none")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Logged flight, at ``scenario.log.rate_hz``.

    Attributes
    ----------
    time : (N,) [s]
    state : (N, 12) true state (see :mod:`quadnav.frames` for the order and units)
    estimate : (N, 12) navigation state the controller acted on: the UKF estimate, or the raw
        measurements when the UKF is off
    covariance_diag : (N, 12) diagonal of the UKF covariance (NaN without the UKF)
    reference : (N, 4) desired x, y, z [m] and yaw [rad]
    attitude_desired : (N, 3) desired roll, pitch, yaw [rad] from eqs. (30)-(31)
    mode : (N,) navigation mode index (0 GPS, 1 accelerometer / dead reckoning, 2 failsafe:
        position declared invalid), see ``mode_names``
    satellites : (N,) satellite count of the latest GPS epoch
    hdop : (N,) horizontal dilution of precision of the latest epoch (NaN for the simple model
        or without a fix)
    motor_speeds : (N, 4) [rad/s]
    inputs : (N, 4) delivered U1 [N], U2..U4 [N m]
    nis : (N,) normalised innovation squared of the latest filter update (NaN without)
    nis_dof : (N,) its degrees of freedom (the dimension of that update's measurement)
    nees : (N, 3) normalised estimation error squared of position, velocity and attitude
        after the latest estimator step, from the full 3x3 covariance blocks (3 degrees of
        freedom each; NaN without a filter); see ``docs/consistency.md``
    events : list of :class:`Event`
    events_dropped : events that happened beyond the buffer's capacity and were only counted
        (the event that ended the run is always kept); ``events`` then holds the first ones
    event_counts : how many events of each kind happened, exact whether stored or not
        (:meth:`count`); kinds that did not happen are left out
    end_reason : ``"completed"`` or the terminal event's kind
    saturation_fraction : share of control steps in which a motor sat on a limit
    scenario, seed : what produced this result
    cn0_dbhz : (N,) mean C/N0 of the satellites used [dB-Hz] (NaN unless the receiver's
        C/N0 model runs: ``faults.gnss_jamming`` configured, or ``gnss.nlos``); fix_type :
        (N,) 0 none, 2 two-dimensional, 3 three-dimensional (``docs/threats.md``; both in the
        exported columns only with a GNSS threat)
    eph, epv : (N,) the receiver's reported horizontal accuracy (RMS) and vertical standard
        deviation of its latest output [m] (``gnss.accuracy_scale`` times its covariance's;
        NaN without a fix; exported as ``eph_m``, ``epv_m`` with the geometry receiver)
    aid_states, aid_variances : (N, 4) the fused filters' aid states after the 15 core ones
        and their variances, in the order of the flown sources' ``STATE_NAMES``
        (:mod:`quadnav.navigation.sources`; with a barometer, column 0 is its offset [m]); NaN
        where there is none
    """

    time: np.ndarray
    state: np.ndarray
    estimate: np.ndarray
    covariance_diag: np.ndarray
    reference: np.ndarray
    attitude_desired: np.ndarray
    mode: np.ndarray
    satellites: np.ndarray
    hdop: np.ndarray
    motor_speeds: np.ndarray
    inputs: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    nees: np.ndarray
    events: list[Event]
    events_dropped: int
    end_reason: str
    saturation_fraction: float
    scenario: Scenario
    seed: int
    mode_names: tuple[str, ...] = field(default=MODE_NAMES)
    aid_states: np.ndarray | None = None
    aid_variances: np.ndarray | None = None
    cn0_dbhz: np.ndarray | None = None
    fix_type: np.ndarray | None = None
    eph: np.ndarray | None = None
    epv: np.ndarray | None = None
    event_counts: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_buffers(
        cls,
        scenario,
        seed,
        buf,
        n_log,
        n_ev,
        n_ev_happened,
        end_code,
        sat_steps,
        ctrl_steps,
        copy: bool = True,
    ):
        """Wrap the kernel's log buffers. ``copy=False`` gives views into ``buf``: only for a
        caller that reduces the result before it reuses the buffers (the campaign runner)."""
        n = int(n_log)

        def take(a):
            return a[:n].copy() if copy else a[:n]

        events = [
            Event(float(buf.ev_time[i]), EVENT_NAMES[int(buf.ev_kind[i])], float(buf.ev_value[i]))
            for i in range(int(n_ev))
        ]
        return cls(
            time=take(buf.time),
            state=take(buf.state),
            estimate=take(buf.nav),
            covariance_diag=take(buf.cov_diag),
            reference=take(buf.ref),
            attitude_desired=take(buf.att_des),
            mode=take(buf.mode),
            satellites=take(buf.sats),
            hdop=take(buf.hdop),
            motor_speeds=take(buf.omega),
            inputs=take(buf.u),
            nis=take(buf.nis),
            nis_dof=take(buf.nis_dof),
            nees=take(buf.nees),
            events=events,
            events_dropped=int(n_ev_happened) - int(n_ev),
            end_reason="completed" if end_code == 0 else EVENT_NAMES[int(end_code)],
            saturation_fraction=float(sat_steps) / max(int(ctrl_steps), 1),
            scenario=scenario,
            seed=int(seed),
            aid_states=take(buf.aid_x),
            aid_variances=take(buf.aid_var),
            cn0_dbhz=take(buf.cn0),
            fix_type=take(buf.fix_type),
            eph=take(buf.eph),
            epv=take(buf.epv),
            event_counts={EVENT_NAMES[c]: int(k) for c, k in enumerate(buf.ev_counts) if k},
        )

    @property
    def completed(self) -> bool:
        return self.end_reason == "completed"

    def events_of(self, kind: str) -> list[Event]:
        """The stored events of ``kind`` (the first ones only when ``events_dropped``)."""
        return [e for e in self.events if e.kind == kind]

    def count(self, kind: str) -> int:
        """How many events of ``kind`` happened, stored or not (exact past the buffer)."""
        if self.event_counts:  # the loop's (SimulationResult.from_buffers)
            return int(self.event_counts.get(kind, 0))
        return sum(e.kind == kind for e in self.events)

    def metrics(self) -> dict[str, Any]:
        """The metrics of :mod:`quadnav.analysis` for this run."""
        from ..analysis.metrics import compute_metrics

        return compute_metrics(self)

    # ---------------------------------------------------------------------------- export
    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (units in the names) for CSV and data-frame export."""
        cols: dict[str, np.ndarray] = {"time_s": self.time}
        for j, name in enumerate(STATE_NAMES):
            cols[f"true_{name}"] = self.state[:, j]
        for j, name in enumerate(STATE_NAMES):
            cols[f"est_{name}"] = self.estimate[:, j]
        for j, name in enumerate(STATE_NAMES):
            unit = name.rsplit("_", 1)[1]
            cols[f"var_{name.rsplit('_', 1)[0]}_{unit}2"] = self.covariance_diag[:, j]
        for j, name in enumerate(("x_m", "y_m", "z_m", "yaw_rad")):
            cols[f"ref_{name}"] = self.reference[:, j]
        for j, name in enumerate(("roll_rad", "pitch_rad", "yaw_rad")):
            cols[f"des_{name}"] = self.attitude_desired[:, j]
        cols["mode"] = self.mode.astype(np.int64)
        cols["satellites"] = self.satellites.astype(np.int64)
        cols["hdop"] = self.hdop
        if self.scenario.gps.model == "geometry" and self.eph is not None:
            cols["eph_m"] = self.eph
            cols["epv_m"] = self.epv
        for j in range(4):
            cols[f"motor{j + 1}_radps"] = self.motor_speeds[:, j]
        for j, name in enumerate(("U1_N", "U2_Nm", "U3_Nm", "U4_Nm")):
            cols[name] = self.inputs[:, j]
        cols["nis"] = self.nis
        cols["nis_dof"] = self.nis_dof.astype(np.int64)
        for j, name in enumerate(("position", "velocity", "attitude")):
            cols[f"nees_{name}"] = self.nees[:, j]
        if self.scenario.faults.threats() and self.cn0_dbhz is not None:
            # Only with a GNSS threat, so that every other run's file keeps its columns.
            cols["cn0_dbhz"] = self.cn0_dbhz
            cols["fix_type"] = self.fix_type.astype(np.int64)
        return cols

    def to_csv(self, path: str | Path) -> Path:
        """Write the time series to ``path`` (one row per log sample, header with units)."""
        path = Path(path)
        cols = self.columns()
        names = list(cols)
        data = np.column_stack([cols[k].astype(np.float64) for k in names])
        # 12 significant digits round-trips the logged float64 values closely enough for
        # analysis while keeping the file about half the size of full precision.
        np.savetxt(path, data, delimiter=",", fmt="%.12g", header=",".join(names), comments="")
        return path

    def to_parquet(self, path: str | Path) -> Path:
        """Write the time series to ``path`` as Parquet (the columns of :meth:`to_csv`, each at
        its own dtype and full precision, zstd-compressed; fig9-multimode's 22,001 rows: 10.2 MB
        against 18.7 MB of CSV at 12 digits)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = Path(path)
        table = pa.table(self.columns())
        meta = {
            b"quadnav.scenario": self.scenario.name.encode(),
            b"quadnav.seed": str(self.seed).encode(),
        }
        # a CRC-32 on every data page, so that a reader that checks them
        # (page_checksum_verification=True) refuses a flipped bit instead of reading it
        pq.write_table(
            table.replace_schema_metadata(meta), path, compression="zstd", write_page_checksum=True
        )
        return path

    def to_tlog(self, path: str | Path, home=None, **kwargs) -> Path:
        """Write the run as a MAVLink 2 telemetry log (``.tlog``, needs ``quadnav[mavlink]``):
        the estimate as GLOBAL_POSITION_INT and ATTITUDE, GPS_RAW_INT, EKF_STATUS_REPORT,
        events as STATUSTEXT, the truth as SIM_STATE. ``home``: (lat [deg], lon [deg][, alt
        [m]]) of the local frame's origin (x east, y north, z up), by default the scenario's
        ``[gnss]`` location. Options and the messages:
        :func:`quadnav.telemetry.tlog.write_tlog` and ``docs/ecosystem.md``."""
        from ..telemetry.tlog import write_tlog

        return write_tlog(self, path, home=home, **kwargs)

    def to_ulog(self, path: str | Path, home=None) -> Path:
        """Write the run as a PX4 ULog (``.ulg``, needs ``quadnav[logs]``) for PX4 Flight
        Review and PlotJuggler: the estimate under PX4's topics (``vehicle_attitude``,
        ``vehicle_local_position``, ...), the truth as PX4 SITL's ``*_groundtruth``, an ideal
        IMU from the truth as ``sensor_combined``, the receiver's status as
        ``vehicle_gps_position``, events as logged texts. ``home``: as :meth:`to_tlog`. The
        topics and their sources: :func:`quadnav.logs.ulog.write`."""
        from ..logs.ulog import write

        return write(self, path, home=home)

    def to_dataframe(self):
        """The time series as a :class:`pandas.DataFrame` (needs ``quadnav[pandas]``)."""
        try:
            import pandas as pd
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError("to_dataframe() needs pandas: pip install 'quadnav[pandas]'") from err
        return pd.DataFrame(self.columns())

    def events_json(self) -> list[dict[str, Any]]:
        return [{"time_s": e.time_s, "kind": e.kind, "value": e.value} for e in self.events]

    def summary(self) -> dict[str, Any]:
        """Metrics, events and provenance, ready for ``json.dump``."""
        return {
            "scenario": self.scenario.name,
            "seed": self.seed,
            "end_reason": self.end_reason,
            "metrics": self.metrics(),
            "events": self.events_json(),
            "events_dropped": self.events_dropped,
            "event_counts": dict(self.event_counts),
            "filter_noise": self.filter_noise(),
        }

    def filter_noise(self) -> dict[str, Any]:
        """The estimator's noise figures beside its sensors' (``quadnav.sim.tuning``)."""
        from .tuning import noise_figures

        return {f.field: f.to_json() for f in noise_figures(self.scenario)}

    def resolved_scenario(self) -> Scenario:
        """The scenario with the seed this run actually used: loading and flying it again
        reproduces this result."""
        import dataclasses

        if self.scenario.seed == self.seed:
            return self.scenario
        return dataclasses.replace(self.scenario, seed=self.seed)

    def save(self, out_dir: str | Path, plots: bool = True, timeseries: str = "csv") -> list[Path]:
        """Write ``metrics.json`` (strict JSON), the time series (``timeseries`` one of
        :data:`TIMESERIES_FORMATS`: ``timeseries.csv``, ``timeseries.parquet`` or none),
        ``scenario.toml`` (resolved, with the seed of this run) and plots (none for a run that
        logged no row: one stopped before its first tick)."""
        from ..validation import check_choice

        check_choice("timeseries", timeseries, TIMESERIES_FORMATS)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        from ..fileio import dumps_json

        p = out / "metrics.json"
        p.write_text(dumps_json(self.summary()), encoding="utf-8")  # strict JSON: NaN -> null
        written.append(p)
        if timeseries == "csv":
            written.append(self.to_csv(out / "timeseries.csv"))
        elif timeseries == "parquet":
            written.append(self.to_parquet(out / "timeseries.parquet"))
        p = out / "scenario.toml"
        p.write_text(self.resolved_scenario().to_toml(), encoding="utf-8")
        written.append(p)
        # A run stopped before its first tick (Ctrl-C as it started) has no row to draw.
        if plots and self.time.size:
            from ..analysis.plots import plot_run

            fig = plot_run(self)
            p = out / "flight.png"
            fig.savefig(p, dpi=110)
            import matplotlib.pyplot as plt

            plt.close(fig)
            written.append(p)
        return written

    def plot(self, **kwargs):
        """Figure with 3-D path, top and side views and errors over time (not shown)."""
        from ..analysis.plots import plot_run

        return plot_run(self, **kwargs)
