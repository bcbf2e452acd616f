"""A saved run read back: the folder that ``quadnav run``, ``quadnav reproduce`` and
:meth:`SimulationResult.save <quadnav.sim.results.SimulationResult.save>` write.

Such a folder holds ``metrics.json`` (metrics, events, seed, end reason), ``scenario.toml``
(resolved, with the seed actually flown) and the time series, ``timeseries.parquet`` or
``timeseries.csv`` (the columns of :meth:`SimulationResult.columns
<quadnav.sim.results.SimulationResult.columns>`, one row per log sample, units in the names).

* :func:`read_timeseries` reads either time series file into ``{column: array}``;
* :func:`load_run` rebuilds the :class:`~quadnav.sim.results.SimulationResult` from the folder,
  so that its figures (``.plot()``), metrics and flight review can be made again without
  flying (``quadnav reproduce`` writes Parquet by default: it is a third of the CSV's size);
* :func:`write_timeseries` writes the Parquet file ``reproduce`` writes.

A folder or file that cannot be read back raises one-line :class:`~quadnav.validation.
ScenarioError` naming the file and what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..frames import STATE_NAMES
from ..validation import ScenarioError

__all__ = ["TIMESERIES_FILES", "load_run", "read_timeseries", "write_timeseries"]

#: The time series file names of a run folder, in the order :func:`load_run` looks for them.
TIMESERIES_FILES = ("timeseries.parquet", "timeseries.csv")


def write_timeseries(res, path: str | Path) -> Path:
    """Write ``res.columns()`` to ``path``: Parquet for a ``.parquet`` name, else CSV.

    Parquet keeps each column at its dtype and full precision, zstd-compressed, with a CRC-32
    on every data page (a flipped bit is refused on reading, not read) and the scenario's name
    and seed in the file's metadata. The floating-point columns are stored byte-stream split
    and without a dictionary: a simulated signal repeats almost no value, and zstd compresses
    the split exponent bytes well. Measured on ``fig9-multimode`` (22,001 rows, 60 columns):
    6.8 MB, against 10.2 MB for :meth:`SimulationResult.to_parquet
    <quadnav.sim.results.SimulationResult.to_parquet>`'s default encoding and 18.7 MB of CSV
    at 12 significant digits."""
    path = Path(path)
    if path.suffix != ".parquet":
        return res.to_csv(path)
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(res.columns())
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    others = [f.name for f in table.schema if f.name not in floats]
    meta = {
        b"quadnav.scenario": res.scenario.name.encode(),
        b"quadnav.seed": str(res.seed).encode(),
    }
    pq.write_table(
        table.replace_schema_metadata(meta),
        path,
        compression="zstd",
        use_dictionary=others,
        use_byte_stream_split=floats,
        write_page_checksum=True,
    )
    return path


def _timeseries_path(path: Path) -> Path:
    """The time series file of ``path`` (a file, or a run folder holding one)."""
    if path.is_dir():
        for name in TIMESERIES_FILES:
            if (path / name).is_file():
                return path / name
        raise ScenarioError(
            "",
            f"run folder {str(path)!r} has no time series ({' or '.join(TIMESERIES_FILES)}); "
            "it was written with --timeseries none",
        )
    if not path.is_file():
        raise ScenarioError("", f"time series {str(path)!r} does not exist")
    return path


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a run's time series, ``{name: (N,) array}`` in the file's order.

    ``path``: ``timeseries.parquet`` or ``timeseries.csv``, or a run folder holding one (the
    Parquet file first). Integer columns (``mode``, ``satellites``, ...) come back as integers,
    also from the CSV, which writes every value as a number. Parquet pages are verified against
    their checksums. For a :class:`pandas.DataFrame`: ``pandas.DataFrame(read_timeseries(p))``.
    """
    p = _timeseries_path(Path(path))
    if p.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(p, page_checksum_verification=True)
        except (pa.ArrowException, OSError) as err:
            msg = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise ScenarioError(
                "", f"time series {str(p)!r} is not a readable Parquet file: {msg}"
            ) from None
        return {name: table.column(name).to_numpy() for name in table.column_names}
    return _read_csv(p)


#: Columns written as integers (``SimulationResult.columns``): read back as ``int64``.
INTEGER_COLUMNS = ("mode", "satellites", "nis_dof", "fix_type")


def _read_csv(p: Path) -> dict[str, np.ndarray]:
    try:
        with open(p, encoding="utf-8") as fh:
            names = fh.readline().strip().split(",")
            start = fh.tell()
            # A header alone is a run that logged no row (stopped before its first tick).
            line = fh.readline()
            while line and not line.strip():
                line = fh.readline()
            empty = not line
            fh.seek(start)
            data = np.empty((0, len(names))) if empty else np.loadtxt(fh, delimiter=",", ndmin=2)
    except (ValueError, UnicodeDecodeError) as err:
        raise ScenarioError("", f"time series {str(p)!r} is not a quadnav CSV: {err}") from None
    if "time_s" not in names or data.shape[1] != len(names):
        raise ScenarioError(
            "", f"time series {str(p)!r} is not a quadnav CSV (a header with time_s, then numbers)"
        )
    cols = {name: data[:, j] for j, name in enumerate(names)}
    for name in INTEGER_COLUMNS:
        if name in cols:
            cols[name] = cols[name].astype(np.int64)
    return cols


def _stack(cols: dict[str, np.ndarray], names, origin: str) -> np.ndarray:
    missing = [n for n in names if n not in cols]
    if missing:
        raise ScenarioError("", f"time series {origin!r} lacks the column(s) {', '.join(missing)}")
    return np.column_stack([np.asarray(cols[n], dtype=np.float64) for n in names])


def _read_json(p: Path) -> dict:
    from ..fileio import read_text

    try:
        data = json.loads(read_text(p, "metrics file"))
    except json.JSONDecodeError as err:
        raise ScenarioError("", f"metrics file {str(p)!r} is not JSON: {err}") from None
    if not isinstance(data, dict) or not {"seed", "end_reason", "events"} <= set(data):
        raise ScenarioError(
            "", f"metrics file {str(p)!r} is not a run's metrics.json (no seed, end_reason, events)"
        )
    return data


def load_run(folder: str | Path):
    """The :class:`~quadnav.sim.results.SimulationResult` saved in ``folder`` (by ``quadnav run``,
    ``quadnav reproduce`` or ``SimulationResult.save``), without flying it again.

    Read from ``scenario.toml``, ``metrics.json`` (seed, events, end reason, saturation) and the
    time series (:func:`read_timeseries`). What the files do not hold is left out: the fused
    filters' aid states (``aid_states``, ``aid_variances``: None), and the receiver's C/N0 and
    fix type of a run with no GNSS threat and its eph/epv with the simple GPS model (None, as
    the result of a run that logged none). From a Parquet file the series, and so the metrics,
    are the flown run's exactly; from the CSV to its 12 significant digits.
    """
    from ..sim.results import Event, SimulationResult
    from ..sim.scenarios import load_scenario

    folder = Path(folder)
    if not folder.is_dir():
        raise ScenarioError("", f"run folder {str(folder)!r} does not exist or is not a folder")
    for name in ("scenario.toml", "metrics.json"):
        if not (folder / name).is_file():
            raise ScenarioError(
                "", f"run folder {str(folder)!r} has no {name}: give a folder 'quadnav run' wrote"
            )
    scenario = load_scenario(folder / "scenario.toml")
    summary = _read_json(folder / "metrics.json")
    ts = _timeseries_path(folder)
    cols = read_timeseries(ts)
    origin = str(ts)

    def stack(prefix_names):
        return _stack(cols, prefix_names, origin)

    var_names = [f"var_{n.rsplit('_', 1)[0]}_{n.rsplit('_', 1)[1]}2" for n in STATE_NAMES]

    def optional(name, dtype=np.float64):
        return np.asarray(cols[name], dtype=dtype) if name in cols else None

    return SimulationResult(
        time=stack(["time_s"])[:, 0],
        state=stack([f"true_{n}" for n in STATE_NAMES]),
        estimate=stack([f"est_{n}" for n in STATE_NAMES]),
        covariance_diag=stack(var_names),
        reference=stack([f"ref_{n}" for n in ("x_m", "y_m", "z_m", "yaw_rad")]),
        attitude_desired=stack([f"des_{n}" for n in ("roll_rad", "pitch_rad", "yaw_rad")]),
        mode=stack(["mode"])[:, 0].astype(np.int64),
        satellites=stack(["satellites"])[:, 0].astype(np.int64),
        hdop=stack(["hdop"])[:, 0],
        motor_speeds=stack([f"motor{j}_radps" for j in range(1, 5)]),
        inputs=stack(["U1_N", "U2_Nm", "U3_Nm", "U4_Nm"]),
        nis=stack(["nis"])[:, 0],
        nis_dof=stack(["nis_dof"])[:, 0].astype(np.int64),
        nees=stack([f"nees_{n}" for n in ("position", "velocity", "attitude")]),
        events=[
            Event(float(e["time_s"]), str(e["kind"]), _float(e["value"])) for e in summary["events"]
        ],  # fmt: skip
        events_dropped=int(summary.get("events_dropped", 0)),
        end_reason=str(summary["end_reason"]),
        saturation_fraction=_float(summary.get("metrics", {}).get("motor_saturation_fraction")),
        scenario=scenario,
        seed=int(summary["seed"]),
        cn0_dbhz=optional("cn0_dbhz"),
        fix_type=optional("fix_type", np.int64),
        eph=optional("eph_m"),
        epv=optional("epv_m"),
        # exact per kind, also where the event list was cut (metrics.json since issue 27)
        event_counts={str(k): int(v) for k, v in summary.get("event_counts", {}).items()},
    )


def _float(v) -> float:
    """A JSON number, ``null`` (strict JSON's NaN) as NaN."""
    return float("nan") if v is None else float(v)
