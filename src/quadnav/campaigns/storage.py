"""A campaign's output folder: resolved campaign, manifest, incremental Parquet parts, result.

Layout of ``DIR``::

    campaign.toml     the resolved campaign (base scenario in full); fixes what DIR holds
    manifest.json     quadnav and library versions, run counts, status, last session's timing,
                      the SHA-256 of every part and of runs.parquet, and its own
    runs/part-*.parquet   one file per finished batch, each written to a temporary name and
                      renamed, so a killed campaign leaves only whole parts behind
    runs.parquet      all rows sorted by run index, written when every run is done

Nothing stored is trusted unverified. Every Parquet file is written with page checksums (CRC-32
of each data page) and read back with them checked; ``manifest.json`` records the SHA-256 of
each part and of ``runs.parquet`` and a SHA-256 of its own content. Resuming decodes each part
whole (every column, every page checksum, its schema and its campaign fingerprint, its content
hash when the manifest holds one) and schedules only the missing runs; a part that fails is
moved to ``runs/quarantine/`` and its runs are computed again, so the command a report's error
names (the same ``quadnav campaign`` on the folder) repairs what it found. Rows hold
nothing about where or when a run was computed, so the same campaign gives the same
``runs.parquet`` bytes whatever the number of workers or the order in which batches finished.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..sim.results import COUNTED_EVENTS
from .spec import METRICS, Campaign, CampaignError, escape_column

__all__ = ["CampaignStore", "read_runs", "row_schema", "rows_to_table"]

CAMPAIGN_FILE = "campaign.toml"
MANIFEST_FILE = "manifest.json"
RUNS_FILE = "runs.parquet"
PARTS_DIR = "runs"
#: Under PARTS_DIR: parts that could not be read or belong to another campaign, set aside.
QUARANTINE_DIR = "quarantine"
_LOCK_FILE = ".lock"
_ARROW_TYPES = {str: pa.string(), bool: pa.bool_(), int: pa.int64(), float: pa.float64()}
EVENT_TYPE = pa.list_(
    pa.struct([("time_s", pa.float64()), ("kind", pa.string()), ("value", pa.float64())])
)


def row_schema(campaign: Campaign) -> pa.Schema:
    """Columns of a campaign's result rows, in order.

    ``index``, ``point``, ``case`` (with ``[[cases]]`` only), one column per overridden scenario
    field (its dotted path; the resolved value), ``seed_index``, ``seed``, the kept metrics,
    ``escape_time_<h>m_s`` per threshold, ``events_<kind>`` counts and ``events`` (all events).
    """
    fields = [pa.field("index", pa.int64()), pa.field("point", pa.int64())]
    if campaign.cases:
        fields.append(pa.field("case", pa.string()))
    values = [campaign.point_values(p) for p in campaign.points]
    for path in campaign.override_paths:
        fields.append(pa.field(path, pa.array([v[path] for v in values]).type))
    fields += [pa.field("seed_index", pa.int64()), pa.field("seed", pa.int64())]
    fields += [pa.field(m, _ARROW_TYPES[METRICS[m]]) for m in campaign.metrics]
    fields += [pa.field(escape_column(h), pa.float64()) for h in campaign.escape_thresholds_m]
    if campaign.corridor_width_m is not None:
        from ..analysis.survival import SURVIVAL_COLUMNS

        fields += [pa.field(k, _ARROW_TYPES[v]) for k, v in SURVIVAL_COLUMNS.items()]
    fields += [pa.field(f"events_{k}", pa.int64()) for k in COUNTED_EVENTS]
    fields.append(pa.field("events", EVENT_TYPE))
    meta = {"quadnav_version": __version__, "campaign_sha256": campaign.fingerprint()}
    return pa.schema(fields, metadata=meta)


def rows_to_table(campaign: Campaign, rows: list[dict[str, Any]], schema=None) -> pa.Table:
    """Complete the workers' rows with the point, overrides and seed, as an Arrow table."""
    schema = schema if schema is not None else row_schema(campaign)
    values: dict[int, dict[str, Any]] = {}
    full = []
    for row in rows:
        i = int(row["index"])
        p = campaign.point_of(i)
        if p not in values:
            point = campaign.points[p]
            values[p] = {"point": p, **({"case": point.case} if campaign.cases else {})}
            values[p].update(campaign.point_values(point))
        full.append(
            {
                **row,
                **values[p],
                "seed_index": i % campaign.seeds_per_point,
                "seed": campaign.seed_of(i),
            }
        )
    return pa.Table.from_pylist(full, schema=schema)


@functools.cache
def _versions() -> dict[str, str]:
    import dask
    import distributed
    import numba

    return {
        "quadnav": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "pyarrow": pa.__version__,
        "dask": dask.__version__,
        "distributed": distributed.__version__,
    }


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _write_parquet_atomic(table: pa.Table, path: Path) -> str:
    """Write ``table`` with a CRC-32 on every data page (so that a reader finds a flipped bit
    in the values); returns the SHA-256 of the bytes written, for the manifest."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd", write_page_checksum=True)
    data = sink.getvalue().to_pybytes()
    _write_atomic(path, data)
    return _sha256(data)


class CampaignStore:
    """The output folder of one campaign (see the module docstring for the layout).

    Use as a context manager: entering takes an exclusive lock on the folder (released even if
    the process is killed), checks that it holds this campaign or nothing, and finds the runs
    already done (:attr:`done`).
    """

    def __init__(self, out: str | Path, campaign: Campaign):
        self.out = Path(out)
        self.campaign = campaign
        self.schema = row_schema(campaign)
        self.done: set[int] = set()
        #: SHA-256 of each verified part (by file name) and of runs.parquet, for the manifest.
        self.part_sha: dict[str, str] = {}
        self.runs_sha: str | None = None
        self.created = False
        self.existed = False
        self._lock = None

    # -------------------------------------------------------------------- open / close
    def __enter__(self) -> CampaignStore:
        out = self.out
        if out.exists() and not out.is_dir():
            raise CampaignError("--out", f"{str(out)!r} exists and is not a folder")
        text = self.campaign.to_toml()
        existing = out / CAMPAIGN_FILE
        if existing.is_file():
            from ..fileio import MAX_TOML_BYTES, read_text

            old = read_text(existing, "campaign file", CampaignError, MAX_TOML_BYTES)
            self._check_same(old, text)
        elif out.is_dir() and any(out.iterdir()):
            raise CampaignError(
                "--out", f"{str(out)!r} is not empty and holds no campaign; choose a new folder"
            )
        self.existed = out.is_dir()
        try:
            (out / PARTS_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise CampaignError(
                "--out", f"{str(out)!r} cannot be created ({err.strerror})"
            ) from None
        self._take_lock()
        try:
            self.created = not existing.is_file()
            if self.created:
                _write_atomic(existing, text.encode("utf-8"))
            self.done = self._scan_parts()
            self.write_manifest("running")
        except BaseException:
            self.__exit__()  # refused (e.g. a bad part that cannot be set aside): unlock
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def discard_new(self) -> None:
        """Remove the folder again if this store created it and nothing was written yet."""
        if self.created and not self.done:
            self.__exit__()
            for name in (CAMPAIGN_FILE, MANIFEST_FILE, _LOCK_FILE):
                (self.out / name).unlink(missing_ok=True)
            # the folder itself only if this store made it (a user's empty folder stays)
            for d in (self.out / PARTS_DIR,) + (() if self.existed else (self.out,)):
                try:
                    d.rmdir()
                except OSError:
                    pass

    def _check_same(self, old: str, new: str) -> None:
        if old != new:
            first = next(
                (
                    f"{a.strip()!r} became {b.strip()!r}"
                    for a, b in zip(old.splitlines(), new.splitlines(), strict=False)
                    if a != b
                ),
                "different length",
            )
            raise CampaignError(
                "--out",
                f"{str(self.out)!r} holds a different campaign ({first}); "
                "choose a new folder or delete it",
            )
        manifest = self.read_manifest()
        version = manifest.get("versions", {}).get("quadnav")
        if version is not None and version != __version__:
            raise CampaignError(
                "--out",
                f"{str(self.out)!r} was started with quadnav {version}, this is {__version__}; "
                "resuming would mix versions, choose a new folder",
            )

    def _take_lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        f = open(self.out / _LOCK_FILE, "a+")  # noqa: SIM115 - held until __exit__
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            raise CampaignError(
                "--out", f"another quadnav campaign is writing to {str(self.out)!r}"
            ) from None
        self._lock = f

    def _scan_parts(self) -> set[int]:
        """Indices of the runs in the parts; a part that fails :func:`verify_part` (damaged,
        written for another campaign, other columns) is moved to ``runs/quarantine/`` (one
        warning line) and its runs recomputed."""
        done: set[int] = set()
        for tmp in (self.out / PARTS_DIR).glob(".*.tmp"):
            tmp.unlink()  # a part whose writer was killed before the rename
        fingerprint = self.campaign.fingerprint()
        recorded = _recorded_parts(self.read_manifest())
        for part in self.parts():
            try:
                table, sha = verify_part(
                    part, self.schema, fingerprint, self.campaign.n_runs, recorded.get(part.name)
                )
            except CampaignError as err:
                self.quarantine(part, err.message)
                continue
            # a part written but not yet recorded (killed in between) is adopted once verified
            self.part_sha[part.name] = sha
            done.update(int(i) for i in table.column("index").to_numpy())
        return done

    def quarantine(self, part: Path, why: str) -> Path:
        """Move a bad part aside (kept for inspection, never read again). ``why`` is the
        problem, which may start with the part's path (as :func:`read_part_index`'s do): the
        warning names the path once either way.

        A ``runs/quarantine`` that is not a folder (or cannot be made) is a
        :class:`CampaignError` naming it: the part stays where it is, nothing is lost."""
        qdir = self.out / PARTS_DIR / QUARANTINE_DIR
        try:
            qdir.mkdir(exist_ok=True)
        except OSError as err:
            what = "is not a folder" if qdir.exists() else f"cannot be made ({err.strerror})"
            raise CampaignError(
                "--out",
                f"{str(qdir)!r} {what}; a bad part ({part.name}) must be set aside there: "
                "move it away and run again",
            ) from None
        dest = qdir / part.name
        n = 1
        while dest.exists():
            dest = qdir / f"{part.stem}-{n}{part.suffix}"
            n += 1
        os.replace(part, dest)
        problem = why if why.startswith(str(part)) else f"{part} {why}"
        print(
            f"quadnav: warning: {problem}; moved to {dest}, its runs are computed again",
            file=sys.stderr,
        )
        return dest

    # -------------------------------------------------------------------- files
    def parts(self) -> list[Path]:
        return sorted((self.out / PARTS_DIR).glob("part-*.parquet"))

    def write_part(self, table: pa.Table) -> Path:
        """Write one finished batch as a part file (atomically) and mark its runs done."""
        idx = table.column("index").to_numpy()
        name = f"part-{int(idx.min()):08d}"
        path = self.out / PARTS_DIR / f"{name}.parquet"
        n = 1
        while path.exists():  # pragma: no cover - indices of parts never overlap
            path = self.out / PARTS_DIR / f"{name}-{n}.parquet"
            n += 1
        self.part_sha[path.name] = _write_parquet_atomic(table, path)
        self.done.update(int(i) for i in idx)
        # the part's hash is recorded at once: a part without one is only verified by decoding
        self.write_manifest("running")
        return path

    def read_manifest(self) -> dict[str, Any]:
        """The manifest, or ``{}`` when missing or unreadable (it is rewritten on every run)."""
        return _read_manifest(self.out)

    def write_manifest(self, status: str, timing: dict[str, Any] | None = None) -> None:
        c = self.campaign
        data = {
            "campaign": c.name,
            "campaign_sha256": c.fingerprint(),
            "status": status,
            "runs_total": c.n_runs,
            "runs_done": len(self.done),
            "points": c.n_points,
            "seeds_per_point": c.seeds_per_point,
            "versions": _versions(),
        }
        old = self.read_manifest()
        if timing is not None:
            data["timing"] = timing
        elif "timing" in old:
            data["timing"] = old["timing"]
        data["parts_sha256"] = dict(sorted(self.part_sha.items()))
        if self.runs_sha is not None:
            data["runs_sha256"] = self.runs_sha
        data[_SELF_HASH] = _sha256(_canonical(data))
        _write_atomic(self.out / MANIFEST_FILE, (json.dumps(data, indent=2) + "\n").encode())

    def finish(self, timing: dict[str, Any] | None = None) -> Path:
        """Combine the parts into ``runs.parquet`` (sorted by index) once every run is done."""
        table = combine_parts(self.parts(), self.schema, sha256=self.part_sha)
        if table.num_rows != self.campaign.n_runs:
            raise CampaignError(
                "--out",
                f"{str(self.out)!r} has {table.num_rows} of {self.campaign.n_runs} runs; "
                "run the campaign again to complete it",
            )
        path = self.out / RUNS_FILE
        self.runs_sha = _write_parquet_atomic(table, path)
        self.write_manifest("complete", timing)
        return path


#: The manifest's key for the SHA-256 of its own content (:func:`_canonical` of the rest).
_SELF_HASH = "manifest_sha256"


def _canonical(data: dict[str, Any]) -> bytes:
    """The manifest's content as hashed: every key but its own hash, in one fixed form."""
    rest = {k: v for k, v in data.items() if k != _SELF_HASH}
    return json.dumps(rest, sort_keys=True, separators=(",", ":")).encode("ascii")


def _read_manifest(out: Path) -> dict[str, Any]:
    """The manifest, or ``{}`` when missing, unreadable or damaged (its own hash does not
    match): it only caches what the folder's other files say, and is rewritten on every run.
    A manifest without a hash (written before the hashes) is read as it is."""
    p = out / MANIFEST_FILE
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):  # missing, truncated, not UTF-8
        return {}
    if not isinstance(data, dict):
        return {}
    if _SELF_HASH in data:
        try:
            if data[_SELF_HASH] != _sha256(_canonical(data)):
                return {}
        except (TypeError, ValueError):  # pragma: no cover - json.loads gives plain data
            return {}
    return data


def _recorded_parts(manifest: dict[str, Any]) -> dict[str, str]:
    """The parts' SHA-256 the manifest recorded, by file name (``{}`` if none or malformed)."""
    parts = manifest.get("parts_sha256")
    if not isinstance(parts, dict):
        return {}
    return {k: v for k, v in parts.items() if isinstance(k, str) and isinstance(v, str)}


def _bad(path: Path, why: str) -> CampaignError:
    return CampaignError("", f"{path} {why}")


def _reason(err: BaseException) -> str:
    return str(err).splitlines()[0][:100] if str(err) else type(err).__name__


def _decode(path: Path, what: str, sha256: str | None = None) -> tuple[pa.Table, str]:
    """A Parquet file read whole, every data page's CRC checked, and its SHA-256; or
    :class:`CampaignError` when it cannot be read, differs from ``sha256`` (the hash the
    manifest recorded) or does not decode."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise _bad(path, f"cannot be read ({err.strerror or _reason(err)})") from None
    sha = _sha256(data)
    if sha256 is not None and sha != sha256:
        raise _bad(path, f"is damaged (its SHA-256 is not the one {MANIFEST_FILE} recorded)")
    try:
        table = pq.read_table(pa.BufferReader(data), page_checksum_verification=True)
        table.validate(full=True)  # e.g. text that is not UTF-8, offsets out of range
    except (OSError, pa.ArrowException, KeyError, ValueError, IndexError) as err:
        raise _bad(path, f"is not a readable {what} ({_reason(err)})") from None
    return table, sha


def _first_difference(have: pa.Schema, want: pa.Schema) -> str:
    names = set(have.names)
    missing = [n for n in want.names if n not in names]
    if missing:
        return f"no column {missing[0]!r}"
    extra = [n for n in have.names if n not in set(want.names)]
    if extra:
        return f"a column {extra[0]!r} this campaign does not have"
    for f in want:
        g = have.field(f.name)
        if g.type != f.type:
            return f"column {f.name!r} is {g.type}, not {f.type}"
    return "its columns are in another order"


def verify_part(
    part: Path,
    schema: pa.Schema | None,
    fingerprint: str | None,
    n_runs: int | None = None,
    sha256: str | None = None,
    what: str = "Parquet part",
) -> tuple[pa.Table, str]:
    """A part (or ``runs.parquet``) read whole and checked, and its SHA-256; or
    :class:`CampaignError` saying what is wrong with it: unreadable, damaged (a page checksum,
    the content hash ``sha256`` the manifest recorded, text that does not decode), written for
    another campaign (``fingerprint``), other columns than ``schema`` (metadata aside), or run
    indices out of ``0 .. n_runs - 1``."""
    table, sha = _decode(part, what, sha256)
    meta = table.schema.metadata or {}
    theirs = meta.get(b"campaign_sha256", b"").decode("ascii", "replace")
    if fingerprint is not None and theirs != fingerprint:
        raise _bad(part, "was written for another campaign")
    if schema is not None and not table.schema.equals(schema, check_metadata=False):
        diff = _first_difference(table.schema, schema)
        raise _bad(part, f"does not have this campaign's columns ({diff})")
    index = table.schema.field("index") if "index" in table.schema.names else None
    if index is None or index.type != pa.int64() or table.column("index").null_count:
        raise _bad(part, "has no int64 run index column")
    idx = table.column("index").to_numpy()
    if n_runs is not None and idx.size and (idx.min() < 0 or idx.max() >= n_runs):
        raise _bad(part, f"holds run indices outside 0..{n_runs - 1}")
    return table, sha


def read_part_index(part: Path, fingerprint: str | None, n_runs: int | None = None) -> np.ndarray:
    """The ``index`` column of a part after :func:`verify_part` (the whole part is decoded:
    reading the index alone would trust a part whose other columns are damaged)."""
    table, _ = verify_part(part, None, fingerprint, n_runs)
    return table.column("index").to_numpy()


_REPAIR = "run the same quadnav campaign command on the folder to set it aside and recompute"


def combine_parts(
    parts: list[Path],
    schema: pa.Schema | None = None,
    fingerprint: str | None = None,
    sha256: dict[str, str] | None = None,
) -> pa.Table:
    """All part files as one table sorted by run index, each index once, each part verified
    (:func:`verify_part`; ``sha256``: the recorded hashes by file name).

    ``fingerprint`` (default: the schema's ``campaign_sha256``, else the first part's) is the
    campaign every part must have been written for; without ``schema`` every part must have
    the first part's columns."""
    if fingerprint is None and schema is not None and schema.metadata:
        fingerprint = schema.metadata.get(b"campaign_sha256", b"").decode()
    sha256 = sha256 or {}
    tables = []
    for p in parts:
        try:
            t, _ = verify_part(p, schema, fingerprint, None, sha256.get(p.name))
        except CampaignError as err:
            raise CampaignError("", f"{err.message}; {_REPAIR}") from None
        if fingerprint is None:  # the first part's campaign is the one every part must share
            fingerprint = (t.schema.metadata or {}).get(b"campaign_sha256", b"").decode()
        if schema is None:
            schema = t.schema
        tables.append(t)
    if not tables:
        if schema is None:
            raise CampaignError("runs", "no results yet")
        return schema.empty_table()
    tables = [t.replace_schema_metadata(schema.metadata) for t in tables]
    table = pa.concat_tables(tables).sort_by("index")
    idx = table.column("index").to_numpy()
    _, first = np.unique(idx, return_index=True)
    if first.size != idx.size:
        table = table.take(pa.array(first))
    return table


def read_runs(out: str | Path, schema: pa.Schema | None = None) -> tuple[pa.Table, bool]:
    """The result rows of the campaign in ``out`` and whether the campaign is complete.

    A complete campaign's ``runs.parquet``; otherwise whatever parts have been written. Every
    file is verified whole (:func:`verify_part`) against the hashes of a sound manifest and,
    given ``schema`` (:func:`row_schema` of the folder's campaign), against its columns.
    """
    out = Path(out)
    if not (out / CAMPAIGN_FILE).is_file():
        raise CampaignError("", f"{str(out)!r} is not a campaign folder (no {CAMPAIGN_FILE})")
    # campaign.toml is the resolved campaign's text: its hash is the campaign's fingerprint
    try:
        fingerprint = _sha256((out / CAMPAIGN_FILE).read_bytes())
    except OSError as err:
        raise _bad(out / CAMPAIGN_FILE, f"cannot be read ({err.strerror})") from None
    manifest = _read_manifest(out)
    if manifest.get("campaign_sha256", fingerprint) != fingerprint:
        raise _bad(
            out / CAMPAIGN_FILE,
            "is not the campaign its runs were written for (edited or damaged since); "
            "restore it, or run the campaign into a new folder",
        )
    recorded = _recorded_parts(manifest)
    parts = sorted((out / PARTS_DIR).glob("part-*.parquet"))
    runs_sha = manifest.get("runs_sha256")
    if manifest.get("status") == "complete" and (out / RUNS_FILE).is_file():
        try:
            sha = runs_sha if isinstance(runs_sha, str) else None
            table, _ = verify_part(out / RUNS_FILE, schema, fingerprint, None, sha, RUNS_FILE)
            return table, True
        except CampaignError as err:
            # a damaged runs.parquet: the parts it was combined from say the same
            total = manifest.get("runs_total")
            if not parts:
                raise CampaignError("", f"{err.message}; {_REPAIR}") from None
            table = combine_parts(parts, schema, fingerprint, recorded)
            if table.num_rows != total:
                raise CampaignError("", f"{err.message}; {_REPAIR}") from None
            return table, True
    if not parts:
        raise CampaignError("", f"{str(out)!r} holds no finished runs yet")
    return combine_parts(parts, schema, fingerprint, recorded), False
