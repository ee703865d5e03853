"""Rules of the export: what a row is, the range a request may span, the files' encodings.

**Samples** in long form, one row per stored sample: ``timestamp`` (data time, UTC, to the
microsecond: sample k of a chunk is at ``started_at + k / sample_rate_hz``), ``node_id``,
``sensor``, ``position`` (empty for speed), ``unit`` and ``value`` in the stored SI units
(m/s2, kPa, km/h; float32 as stored). Rows come batch by batch in data-time order, each
batch's channels by node. **Windows**: a row per analysis window of the vehicle's active
version, the columns of the windows table. **Faults**: a row per fault detected in the range,
its severity (:mod:`app.analysis.severity`, as the API's fault objects carry it) and its size
in the contract's quantity.

Memory is bounded whatever the range: the rows are read in pages of at most
:data:`PAGE_SAMPLES` samples (or :data:`PAGE_ROWS` windows or faults), each in a read
transaction of its own, turned into one Arrow record batch, written to the CSV or Parquet
encoder (pyarrow) and handed to the client before the next page is read. CSV times are ISO 8601
with a ``Z``; Parquet keeps them as ``timestamp[us, UTC]``, one row group per page.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
from sqlalchemy import Boolean, DateTime, Float, Integer
from sqlalchemy.orm import Session

from app.analysis import repository as analysis_repository
from app.analysis.severity import severity
from app.core.db import Database
from app.core.errors import NotFound
from app.dashboard.service import time_range
from app.export import repository
from app.ingest.repository import SAMPLE_DTYPE
from app.models import AnalysisWindow, Chunk, Fault
from app.vehicles.repository import get_vehicle
from detectors.version import DETECTOR_VERSION
from detectors.vocabulary import BY_KIND

Format = Literal["csv", "parquet"]
MEDIA_TYPES = {"csv": "text/csv; charset=utf-8", "parquet": "application/vnd.apache.parquet"}
#: Most samples one page holds (a batch larger than this is a page alone): 64 Ki samples are
#: about 3 MiB of Arrow columns and 5 MiB of CSV.
PAGE_SAMPLES = 64 * 1024
#: Batches looked at for one page of samples; windows or faults in one page.
PAGE_BATCHES = 256
PAGE_ROWS = 5000
#: The longest range a window or fault export may span.
MAX_TABLE_SPAN = dt.timedelta(days=400)
RANGE_NAMES = ("from", "to")
EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
TIME = pa.timestamp("us", tz="UTC")
SAMPLE_SCHEMA = pa.schema([("timestamp", TIME), ("node_id", pa.string()),
                           ("sensor", pa.string()), ("position", pa.string()),
                           ("unit", pa.string()), ("value", pa.float32())])
#: Windows-table columns an export leaves out: keys and the detector's whole JSON result.
WINDOW_SKIPPED = {"id", "vehicle_id", "identification"}
FAULT_SCHEMA = pa.schema([
    ("fault_id", pa.string()), ("kind", pa.string()), ("position", pa.string()),
    ("status", pa.string()), ("severity", pa.string()), ("detected_at", TIME),
    ("evidence_from", TIME),
    ("resolved_at", TIME), ("resolution", pa.string()), ("quantity", pa.string()),
    ("size", pa.float64()), ("size_std", pa.float64()), ("ratio_to_baseline", pa.float64()),
    ("ratio_ci_low", pa.float64()), ("ratio_ci_high", pa.float64()),
    ("acknowledged_by", pa.string()), ("acknowledged_at", TIME),
    ("detector_version", pa.string())])


def _arrow_type(column) -> pa.DataType:
    if isinstance(column.type.impl if hasattr(column.type, "impl") else column.type, DateTime):
        return TIME
    for sql, arrow in ((Boolean, pa.bool_()), (Float, pa.float64()), (Integer, pa.int64())):
        if isinstance(column.type, sql):
            return arrow
    return pa.string()


WINDOW_SCHEMA = pa.schema([(c.name, _arrow_type(c)) for c in AnalysisWindow.__table__.columns
                           if c.name not in WINDOW_SKIPPED])


@dataclass(frozen=True)
class Export:
    """What a request streams: the file's name and media type, and its bytes, page by page."""

    filename: str
    media_type: str
    content: Iterator[bytes]


# --- encoding --------------------------------------------------------------------------------

class _Sink:
    """A write-only file that keeps what pyarrow wrote until :meth:`take` hands it on."""

    closed = False

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._position = 0

    def write(self, data) -> int:
        self._parts.append(bytes(data))
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        out = b"".join(self._parts)
        self._parts.clear()
        return out


def _iso_times(batch: pa.RecordBatch, schema: pa.Schema) -> pa.RecordBatch:
    """Timestamp columns as ISO 8601 strings (``%S`` carries the microseconds) with a Z."""
    return pa.RecordBatch.from_arrays(
        [pc.strftime(col, format="%Y-%m-%dT%H:%M:%SZ") if pa.types.is_timestamp(col.type)
         else col for col in batch.columns], schema=schema)


def encode(batches: Iterator[pa.RecordBatch], schema: pa.Schema, fmt: Format
           ) -> Iterator[bytes]:
    """The file of ``batches``, yielded as each is encoded (CSV with a header row; Parquet a
    row group per batch)."""
    sink = _Sink()
    if fmt == "parquet":
        writer, convert = pq.ParquetWriter(sink, schema), (lambda b: b)
    else:
        text = pa.schema([pa.field(f.name, pa.string()) if pa.types.is_timestamp(f.type) else f
                          for f in schema])
        writer = pcsv.CSVWriter(sink, text, write_options=pcsv.WriteOptions(
            quoting_style="needed"))
        convert = lambda b: _iso_times(b, text)  # noqa: E731
    try:
        for batch in batches:
            writer.write_batch(convert(batch))
            yield sink.take()
    finally:
        writer.close()
    yield sink.take()


# --- rows ------------------------------------------------------------------------------------

def _micros(t: dt.datetime) -> int:
    return (t - EPOCH) // dt.timedelta(microseconds=1)


def sample_batch(chunks: list[Chunk], since: dt.datetime, until: dt.datetime
                 ) -> pa.RecordBatch:
    """The chunks' samples in [since, until) as rows of :data:`SAMPLE_SCHEMA`."""
    times, values, keys = [], [], []
    for c in chunks:
        samples = np.frombuffer(c.samples, dtype=SAMPLE_DTYPE)
        rate = c.sample_rate_hz
        first = max(0, int(np.ceil((since - c.started_at).total_seconds() * rate - 1e-9)))
        stop = min(samples.size, int(np.ceil((until - c.started_at).total_seconds() * rate
                                             - 1e-9)))
        if stop <= first:
            continue
        k = np.arange(first, stop)
        times.append(_micros(c.started_at) + np.rint(k * (1e6 / rate)).astype(np.int64))
        values.append(samples[first:stop])
        keys.append(((c.node_id, c.sensor, c.position, c.unit), stop - first))
    n = [count for _, count in keys]
    columns = [pa.array(np.concatenate(times) if times else np.array([], np.int64), TIME)]
    for i in range(4):  # node_id, sensor, position, unit: one value per chunk, repeated
        column = pa.array([key[i] for key, _ in keys], pa.string())
        columns.append(pc.take(column, np.repeat(np.arange(len(n)), n)))
    columns.append(pa.array(np.concatenate(values) if values else np.array([], np.float32)))
    return pa.RecordBatch.from_arrays(columns, schema=SAMPLE_SCHEMA)


def window_row(w: AnalysisWindow) -> dict:
    return {f.name: getattr(w, f.name) for f in WINDOW_SCHEMA}


def fault_row(f: Fault) -> dict:
    parameter = BY_KIND[f.kind]
    e = f.estimate
    return {"fault_id": str(f.fault_id), "kind": f.kind, "position": f.position,
            "status": f.status, "severity": severity(f.kind, e),
            "detected_at": f.detected_at, "evidence_from": f.evidence_from,
            "resolved_at": f.resolved_at, "resolution": f.resolution,
            "quantity": parameter.quantity, "size": e.get(parameter.quantity),
            "size_std": e.get(parameter.quantity_std),
            **{k: e.get(k) for k in ("ratio_to_baseline", "ratio_ci_low", "ratio_ci_high")},
            "acknowledged_by": f.acknowledged_by, "acknowledged_at": f.acknowledged_at,
            "detector_version": f.detector_version}


# --- pages -----------------------------------------------------------------------------------

def _sample_pages(database: Database, vehicle_id: str, since: dt.datetime,
                  until: dt.datetime) -> Iterator[pa.RecordBatch]:
    after = None
    while True:
        with database.read() as session:
            candidates = repository.batch_page(session, vehicle_id, since, until, after,
                                               PAGE_BATCHES)
            held, page = 0, []
            for b in candidates:
                if page and held + b.n_samples > PAGE_SAMPLES:
                    break
                page.append(b)
                held += b.n_samples
            if not page:
                return
            chunks = repository.batch_chunks(session, [b.batch_id for b in page])
        after = (page[-1].started_at, page[-1].batch_id)
        yield sample_batch(chunks, since, until)


def _row_pages(database: Database, read: Callable[[Session, tuple | None], list],
               key: Callable, row: Callable, schema: pa.Schema) -> Iterator[pa.RecordBatch]:
    after = None
    while True:
        with database.read() as session:
            items = read(session, after)
            if not items:
                return
            rows = [row(item) for item in items]
        after = key(items[-1])
        yield pa.RecordBatch.from_pylist(rows, schema=schema)


# --- the exports -----------------------------------------------------------------------------

def _checked(database: Database, vehicle_id: str, since: dt.datetime | None,
             until: dt.datetime | None, max_span: dt.timedelta
             ) -> tuple[dt.datetime, dt.datetime, str]:
    """The range checked (errors name ``from`` or ``to``) and the vehicle's active version."""
    since, until = time_range(since, until, max_span, max_span, RANGE_NAMES)
    with database.read() as session:
        if get_vehicle(session, vehicle_id) is None:
            raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
        version = analysis_repository.active_version(session, vehicle_id) or DETECTOR_VERSION
    return since, until, version


def _filename(vehicle_id: str, what: str, since: dt.datetime, until: dt.datetime,
              fmt: Format) -> str:
    stamp = "%Y%m%dT%H%M%SZ"
    return f"{vehicle_id}_{what}_{since:{stamp}}_{until:{stamp}}.{fmt}"


def samples(database: Database, vehicle_id: str, since: dt.datetime, until: dt.datetime,
            fmt: Format, max_span: dt.timedelta) -> Export:
    """Every stored sample of the vehicle with a data time in [since, until), long form."""
    since, until, _ = _checked(database, vehicle_id, since, until, max_span)
    return Export(_filename(vehicle_id, "samples", since, until, fmt), MEDIA_TYPES[fmt],
                  encode(_sample_pages(database, vehicle_id, since, until), SAMPLE_SCHEMA, fmt))


@dataclass(frozen=True)
class Table:
    """A table's export: its page query, the keyset key of a row, the row, the schema."""

    read: Callable
    key: Callable
    row: Callable[..., dict]
    schema: pa.Schema


#: ``windows``: the analysis windows starting in the range; ``faults``: the faults detected in
#: it (both of the vehicle's active version).
TABLES = {"windows": Table(repository.window_page, lambda w: (w.started_at, w.position),
                           window_row, WINDOW_SCHEMA),
          "faults": Table(repository.fault_page, lambda f: (f.detected_at, f.fault_id),
                          fault_row, FAULT_SCHEMA)}


def table(database: Database, vehicle_id: str, what: str, since: dt.datetime,
          until: dt.datetime, fmt: Format) -> Export:
    """The vehicle's rows of :data:`TABLES` ``what`` in [since, until)."""
    t = TABLES[what]
    since, until, version = _checked(database, vehicle_id, since, until, MAX_TABLE_SPAN)
    pages = _row_pages(database, lambda s, after: t.read(s, vehicle_id, version, since, until,
                                                         after, PAGE_ROWS), t.key, t.row,
                       t.schema)
    return Export(_filename(vehicle_id, what, since, until, fmt), MEDIA_TYPES[fmt],
                  encode(pages, t.schema, fmt))
