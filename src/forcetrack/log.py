"""Run logs written as the run goes: a killed run leaves what it did on disk.

Two formats, one interface (``append(row)``, ``flush()``, ``close()``, context manager); a row maps
column name -> number (or, MCAP only, a small 1-D array: joint positions (6,), a TCP pose (7,)):

- :class:`CsvLog` (.csv: spreadsheets, PlotJuggler) appends rows in chunks and flushes each chunk,
  so at most ``flush_every`` rows are in memory. One number per column: an array keeps its first
  element (log arrays to MCAP; :func:`mcap_to_csv` expands them).
- :class:`McapLog` (.mcap: Foxglove, the ROS 2 tools) writes one JSON message per row on one
  channel, in zstd-compressed chunks of ``flush_every`` rows, indexed, CRC-checked, with the run's
  metadata and the columns' units as metadata records. Encoding, compression and writing run on a
  background thread fed by a bounded queue: ``append`` only copies the row (a few us).

:func:`open_log` picks the format from the suffix; :func:`read_log` reads either back as
column -> array; :func:`mcap_to_csv` exports an MCAP log to CSV. For the 1-D loop the columns are
the trace's (``run.TRACE_COLUMNS``, units :data:`TRACE_UNITS`), one row per control period.

A killed run (SIGKILL; the OS still writes what the process handed it): a CSV's last line may be
torn, and :func:`read_csv_log` drops it. An MCAP file lacks its summary and footer and may end in a
torn chunk: the ``mcap`` package's indexed reader (``make_reader(f).iter_messages()``) then fails,
as it starts by reading the footer at the end of the file. :func:`read_mcap_log` reads the file
front to back instead (``mcap.stream_reader.StreamReader``, chunk CRCs checked) and keeps every
complete chunk, so at most the last ``flush_every`` rows (or ``flush_seconds`` of them) are lost.
"""

from __future__ import annotations

import atexit
import json
import math
from collections import deque
import threading
import time
import weakref
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from .errors import ForcetrackError

__all__ = ["CsvLog", "McapLog", "state_schema", "read_csv_log", "read_mcap_log", "read_log", "read_log_metadata",
           "mcap_to_csv", "open_log", "TRACE_UNITS"]

#: Units of the 1-D trace columns (``run.TRACE_COLUMNS``): a column's unit unless one is passed.
TRACE_UNITS = {"t": "s", "X_e": "m", "X_e_told": "m", "X_d": "m", "Xdot_d": "m/s", "X_t": "m",
               "X_a": "m", "F_true": "N", "F": "N", "F_ctrl": "N", "dF": "N", "K_star": "N/m"}


class CsvLog:
    def __init__(self, path: str | Path, columns: Sequence[str], flush_every: int = 250) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._fh = self.path.open("w", encoding="utf-8", newline="")
        self._fh.write(",".join(self.columns) + "\n")
        self._fh.flush()
        self._rows: list[list[float]] = []
        self.flush_every = flush_every

    def append(self, row: dict[str, Any]) -> None:
        self._rows.append([float(np.ravel(row[c])[0]) for c in self.columns])
        if len(self._rows) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            self._fh.write("".join(",".join(f"{v:.9g}" for v in r) + "\n" for r in self._rows))
            self._rows.clear()
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()

    def __enter__(self) -> "CsvLog":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def read_csv_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a log written by :class:`CsvLog` back as column -> array. A torn last line (a killed
    run) is dropped; a log with a header only gives empty columns."""
    p = Path(path)
    lines = p.read_text(encoding="utf-8").split("\n")
    header = lines[0].strip().split(",")
    body = lines[1:-1]  # the last piece is "" after a complete line, else a torn line
    if any(line.strip() for line in body):
        data = np.loadtxt(body, delimiter=",", ndmin=2)
    else:
        data = np.empty((0, len(header)))
    return {c: data[:, i] for i, c in enumerate(header)}


# --- MCAP -------------------------------------------------------------------------------------

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Name of the metadata record that marks a forcetrack log: format, topic, columns, created.
META_LOG = "forcetrack"
#: Metadata records: the run's metadata (e.g. the scenario; values JSON-encoded) and the units.
META_RUN, META_UNITS = "run", "units"
#: Metadata record written when a run ends (``McapLog.add_metadata``): its metrics and safety
#: verdict (values JSON-encoded). A killed run's file has none.
META_RESULT = "result"
LOG_FORMAT = "forcetrack-log/1"
SCHEMA_NAME = "forcetrack.State"

_CLOSE = object()
#: The writer thread looks for new rows this often (s), ten times less often when idle: no
#: per-row signalling on the calling thread.
_POLL = 0.005
_open_logs: "weakref.WeakSet[McapLog]" = weakref.WeakSet()


@atexit.register
def _close_open_logs() -> None:
    """An MCAP log left open at interpreter exit is finished (summary, footer) rather than cut."""
    for log in list(_open_logs):
        try:
            log.close()
        except Exception:  # noqa: BLE001 - exiting anyway; the complete chunks are on disk
            pass


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _str_map(d: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata records are str -> str maps: every value JSON-encoded (``json.loads`` back)."""
    return {str(k): json.dumps(v, default=_json_default, separators=(",", ":")) for k, v in d.items()}


def _num_token(x: Any) -> str:
    """A number as a JSON token, repr precision: NaN -> null, +-inf -> +-1e999 (valid JSON that
    parses back to +-inf, in Python and in JavaScript)."""
    x = float(x)
    if x != x:
        return "null"
    if math.isinf(x):
        return "1e999" if x > 0 else "-1e999"
    return repr(x)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class McapLog:
    """An MCAP run log written as the run goes (see the module docstring).

    ``columns``: the row's keys, in order (a ``t`` column, s, gives the messages' log time). The
    first row fixes each column's kind: a number (float, numpy scalar, or an array of one element,
    as in the 1-D loop's rows) or a 1-D array of fixed length. ``units``: column -> unit string
    (default :data:`TRACE_UNITS`, else ""); ``metadata``: the run's metadata (e.g. the scenario's
    ``to_dict()``), written as a metadata record with JSON-encoded values. Both are also in the
    message schema (a JSON Schema) or the file's first records, so a killed run keeps them.

    Each row is one JSON message on ``topic`` (log time = ``t`` in ns, publish time = the wall clock
    at ``append``), numbers at repr precision (exact round trip; NaN as null, +-inf as +-1e999).
    ``extra``: an object whose ``messages(row)`` gives (topic, message) pairs of Foxglove's
    well-known messages (``foxglove.messages``, protobuf) to write beside the row, on the writer
    thread, e.g. :class:`forcetrack.view.scene.ArmScene` (the 3D view).
    A chunk (zstd) is written and flushed to the OS every ``flush_every`` rows or when the oldest
    row waiting is ``flush_seconds`` old. With ``background`` (default) a writer thread encodes and
    writes, fed by a queue of at most ``max_queue`` rows: ``append`` copies the row (a shallow
    dict copy, arrays to lists) and returns; it waits only while the queue is full (no row is ever
    dropped). ``background=False`` encodes and writes in ``append``. An error found by the writer
    (a row without one of the columns, an array whose length changed) is raised by the next
    ``append``, ``flush`` or ``close``; the rows before it are in the file.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], *, topic: str = "/forcetrack/state",
                 units: Mapping[str, str] | None = None, metadata: Mapping[str, Any] | None = None,
                 flush_every: int = 250, flush_seconds: float = 1.0, background: bool = True,
                 max_queue: int = 10_000, extra: Any = None) -> None:
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        self.path = Path(path)
        self.columns = [str(c) for c in columns]
        if not self.columns or len(set(self.columns)) != len(self.columns):
            raise ForcetrackError(f"log error: columns must be distinct names, got {self.columns}")
        self.topic = topic
        self.flush_every = max(int(flush_every), 1)
        self.flush_seconds = float(flush_seconds)
        self.units = {c: str((units or {}).get(c, TRACE_UNITS.get(c, ""))) for c in self.columns}
        self._t_index = self.columns.index("t") if "t" in self.columns else None
        self._kinds: list[int] | None = None  # per column: 0 number, n > 0 array of n elements
        self._copy: list[tuple[str, Any]] = []  # columns the caller copies, and how
        self._rows = 0
        self._pending = 0
        self._pending_since = 0.0
        self._channel: int | None = None
        self._error: BaseException | None = None
        self._error_reported = False
        self._closed = False
        self._t0 = time.monotonic_ns()

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb")
        self._writer = Writer(self._fh, chunk_size=8 * 2**20, compression=CompressionType.ZSTD)
        from . import __version__

        self._writer.start(profile="", library=f"forcetrack/{__version__}; {LIBRARY_IDENTIFIER}")
        self._writer.add_metadata(META_LOG, {
            "format": LOG_FORMAT, "topic": topic, "columns": json.dumps(self.columns),
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds")})
        self._writer.add_metadata(META_RUN, _str_map(metadata or {}))
        self._writer.add_metadata(META_UNITS, dict(self.units))
        self._fh.flush()

        self.extra = extra
        self._extra_channels: dict[str, int] = {}
        self._keys = [json.dumps(c) for c in self.columns]
        self._thread: threading.Thread | None = None
        self._q: deque[Any] = deque()
        self._max_queue = max(int(max_queue), 1)
        if background:
            self._thread = threading.Thread(target=self._run, name=f"McapLog({self.path.name})",
                                            daemon=True)
            self._thread.start()
        _open_logs.add(self)

    # -- calling thread ---------------------------------------------------------------------

    def append(self, row: Mapping[str, Any]) -> None:
        """Queue one row (column -> number or 1-D array); arrays are copied, so the caller may
        reuse its buffers."""
        if self._closed:
            raise ForcetrackError(f"log error: {self.path} is closed")
        if self._error is not None:
            self._report()
        publish = time.time_ns()
        vals = dict(row)
        if self._kinds is None:
            self._first_row(vals)
        for c, copy in self._copy:
            vals[c] = copy(vals[c])
        if self._thread is None:
            self._handle((publish, vals))
            if self._error is not None:
                self._report()
            return
        q = self._q
        q.append((publish, vals))
        if len(q) > self._max_queue:  # the writer is behind: wait, never drop a row
            while len(q) > self._max_queue and self._thread.is_alive():
                time.sleep(_POLL / 5)
            if not self._thread.is_alive():
                raise ForcetrackError(f"log error: the writer thread of {self.path} has stopped")

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Write a metadata record ``name`` (values JSON-encoded, as the run's) after the rows
        appended so far, e.g. :data:`META_RESULT` when the run ends. :func:`read_log_metadata`
        decodes it."""
        if self._closed:
            raise ForcetrackError(f"log error: {self.path} is closed")
        item = ("meta", str(name), _str_map(values))
        if self._thread is None:
            self._handle(item)
        else:
            self._q.append(item)

    def flush(self) -> None:
        """Write every row appended so far (as a complete chunk) and hand it to the OS; blocks
        until done. Compression is per chunk: flushing often makes the file larger."""
        if self._closed:
            return
        if self._thread is None:
            self._flush_chunk()
        else:
            done = threading.Event()
            self._q.append(done)
            while not done.wait(0.1):
                if not self._thread.is_alive():
                    break
        if self._error is not None:
            self._report()

    def close(self) -> None:
        """Write the remaining rows, the summary (indexes, statistics) and the footer."""
        if self._closed:
            return
        self._closed = True
        _open_logs.discard(self)
        if self._thread is not None:
            self._q.append(_CLOSE)
            self._thread.join()
        try:
            if self._channel is None and self._error is None:
                self._register([0] * len(self.columns) if self._kinds is None else self._kinds)
            self._writer.finish()
        finally:
            self._fh.close()
        if self._error is not None and not self._error_reported:
            self._report()

    def __enter__(self) -> "McapLog":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _first_row(self, row: dict[str, Any]) -> None:
        missing = [c for c in self.columns if c not in row]
        if missing:
            raise ForcetrackError(f"log error: the row has no column {missing[0]!r} "
                                  f"(columns: {', '.join(self.columns)})")
        kinds, copy = [], []
        for c in self.columns:
            v = row[c]
            a = np.asarray(v)
            if a.dtype.kind not in "fiub":
                raise ForcetrackError(f"log error: column {c!r} must be a number or an array of "
                                      f"numbers, got {type(v).__name__}")
            if a.ndim > 1:
                raise ForcetrackError(f"log error: column {c!r} has shape {a.shape}; arrays must "
                                      "be 1-D")
            if a.size == 1:
                kinds.append(0)
                if isinstance(v, np.ndarray):
                    copy.append((c, _item))
                elif isinstance(v, (list, tuple)):
                    copy.append((c, _first))
            else:
                kinds.append(a.size)
                copy.append((c, _tolist))
        self._kinds, self._copy = kinds, copy

    def _report(self) -> None:
        self._error_reported = True
        err = self._error
        raise ForcetrackError(f"log error: writing {self.path} failed: {_one_line(err)}") from err

    # -- writer (background thread, or the caller with background=False) ---------------------

    def _run(self) -> None:
        q = self._q
        nap = _POLL
        while True:
            nap = _POLL if q else min(2 * nap, 10 * _POLL)  # idle: look less often
            while q:
                item = q.popleft()
                if item is _CLOSE:
                    return
                self._handle(item)
            if self._pending and time.monotonic() - self._pending_since >= self.flush_seconds:
                self._handle(None)
            time.sleep(nap)

    def _handle(self, item: Any) -> None:
        try:
            if isinstance(item, tuple) and item[0] == "meta":
                if self._error is None:
                    if self._pending:
                        self._flush_chunk()
                    self._writer.add_metadata(item[1], item[2])
                    self._fh.flush()
            elif isinstance(item, tuple):
                if self._error is None:  # after an error, rows are dropped: append raises
                    self._write_row(*item)
            elif isinstance(item, threading.Event):
                try:
                    if self._error is None:
                        self._flush_chunk()
                finally:
                    item.set()
            elif item is None and self._pending and self._error is None:
                self._flush_chunk()
        except Exception as exc:  # noqa: BLE001 - handed to the calling thread
            self._error = exc

    def _write_row(self, publish: int, row: dict[str, Any]) -> None:
        if self._channel is None:
            self._register(self._kinds)
        try:
            vals = [row[c] for c in self.columns]
        except KeyError as exc:
            raise ForcetrackError(f"row {self._rows} has no column {exc.args[0]!r}") from None
        kinds = self._kinds
        for i, v in enumerate(vals):
            n = kinds[i]
            if n == 0:
                if type(v) is not float:
                    vals[i] = _as_float(v, self.columns[i])
            elif len(v) != n:
                raise ForcetrackError(f"column {self.columns[i]!r} has {len(v)} values, its first "
                                      f"row had {n}")
        text = json.dumps(dict(zip(self.columns, vals)), separators=(",", ":"))
        if "NaN" in text or "Infinity" in text:
            text = self._encode_exact(vals)
        log_time = None
        if self._t_index is not None:
            t = vals[self._t_index]
            if t == t and 0.0 <= t < 1.8e10:
                log_time = round(t * 1e9)
        if log_time is None:
            log_time = time.monotonic_ns() - self._t0
        self._writer.add_message(self._channel, log_time, text.encode(), publish,
                                 sequence=self._rows & 0xFFFFFFFF)
        self._rows += 1
        if self.extra is not None:
            for topic, msg in self.extra.messages(row):
                self._write_extra(topic, msg, log_time, publish)
        if not self._pending:
            self._pending_since = time.monotonic()
        self._pending += 1
        if self._pending >= self.flush_every or time.monotonic() - self._pending_since >= self.flush_seconds:
            self._flush_chunk()

    def _write_extra(self, topic: str, msg: Any, log_time: int, publish: int) -> None:
        """One message of the ``extra`` channels (a ``foxglove.messages`` object: protobuf, its
        schema registered on first use)."""
        cid = self._extra_channels.get(topic)
        if cid is None:
            schema = type(msg).get_schema()
            sid = self._writer.register_schema(schema.name, schema.encoding, bytes(schema.data))
            cid = self._writer.register_channel(topic, "protobuf", sid)
            self._extra_channels[topic] = cid
        self._writer.add_message(cid, log_time, msg.encode(), publish)

    def _encode_exact(self, vals: list[Any]) -> str:
        parts = []
        for key, n, v in zip(self._keys, self._kinds, vals):
            tok = _num_token(v) if n == 0 else "[" + ",".join(_num_token(x) for x in v) + "]"
            parts.append(f"{key}:{tok}")
        return "{" + ",".join(parts) + "}"

    def _flush_chunk(self) -> None:
        self._writer.flush()  # finishes the chunk, writes it and its message index, flushes
        self._pending = 0

    def _register(self, kinds: Sequence[int]) -> None:
        schema = state_schema(self.columns, kinds, self.units)
        sid = self._writer.register_schema(SCHEMA_NAME, "jsonschema",
                                           json.dumps(schema, separators=(",", ":")).encode())
        self._channel = self._writer.register_channel(self.topic, "json", sid)


def state_schema(columns: Sequence[str], kinds: Sequence[int] | None, units: Mapping[str, str]) -> dict[str, Any]:
    """The JSON Schema of the state messages (title ``forcetrack.State``): per column a number, or
    (``kinds[i]`` = n > 0) an array of n numbers, with its unit; ``kinds`` None: a number or an
    array, as the row has it (the live view's)."""
    props: dict[str, Any] = {}
    for i, c in enumerate(columns):
        unit = str(units.get(c, TRACE_UNITS.get(c, "")))
        note = "null stands for NaN"
        n = None if kinds is None else kinds[i]
        if n == 0:
            props[c] = {"type": "number", "unit": unit, "description": f"{unit}; {note}" if unit else note}
        elif n is None:
            props[c] = {"type": ["number", "array", "null"], "items": {"type": ["number", "null"]}, "unit": unit,
                        "description": f"{unit}; {note}" if unit else note}
        else:
            props[c] = {"type": "array", "items": {"type": "number"}, "minItems": n,
                        "maxItems": n, "unit": unit,
                        "description": f"{n} values, {unit}; {note}" if unit else f"{n} values; {note}"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": SCHEMA_NAME,
            "type": "object", "properties": props, "required": list(columns)}


def _item(v: Any) -> Any:
    return v.item() if isinstance(v, np.ndarray) else v


def _first(v: Any) -> Any:
    return v[0] if isinstance(v, (list, tuple)) else v


def _tolist(v: Any) -> list[Any]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def _as_float(v: Any, column: str) -> float:
    try:
        return float(v)
    except TypeError:
        a = np.asarray(v, dtype=float)
        if a.size == 1:
            return float(a.reshape(()))
        raise ForcetrackError(f"column {column!r} was a number in the first row, now has shape "
                              f"{a.shape}") from None


# --- reading ----------------------------------------------------------------------------------

def _mcap_records(p: Path, complete_out: list[bool]) -> Iterator[Any]:
    """The records of an MCAP file front to back (chunks broken up, their CRCs checked). A file
    without the closing magic is a cut one (a killed run): reading stops at its first incomplete
    record. In a complete file, a bad record is an error. ``complete_out[0]``: whether the file
    ends in the closing magic."""
    from mcap.stream_reader import StreamReader

    with p.open("rb") as fh:
        if fh.read(8) != MCAP_MAGIC:
            raise ForcetrackError(f"log error: {p} is not an MCAP file (no MCAP magic)")
        size = fh.seek(0, 2)
        fh.seek(max(size - 8, 0))
        complete = size >= 16 and fh.read(8) == MCAP_MAGIC
        complete_out[0] = complete
        fh.seek(0)
        records = StreamReader(fh, validate_crcs=True).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - the torn end of a killed run's file
                if complete:
                    raise ForcetrackError(f"log error: {p} is a corrupt MCAP file: "
                                          f"{_one_line(exc)}") from exc
                return
            yield rec


def _scan_mcap(path: str | Path) -> tuple[dict[str, dict[str, str]], dict[int, Any], dict[int, Any], list[Any]]:
    from mcap.records import Channel, Message, Metadata, Schema

    p = Path(path)
    if not p.is_file():
        raise ForcetrackError(f"log error: no such file: {p}")
    meta: dict[str, dict[str, str]] = {}
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    messages: list[Any] = []
    complete = [False]
    for rec in _mcap_records(p, complete):
        if isinstance(rec, Message):
            messages.append(rec)
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Metadata):
            meta.setdefault(rec.name, dict(rec.metadata))
    complete = complete[0]
    if META_LOG not in meta:
        raise ForcetrackError(f"log error: {p} is an MCAP file but not a forcetrack log (no "
                              f"{META_LOG!r} metadata record{'' if complete else '; cut before it?'})")
    return meta, schemas, channels, messages


def read_mcap_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read an :class:`McapLog` file back as column -> array: numbers as (n,), arrays as (n, k).
    A cut file (a killed run) gives the rows of its complete chunks."""
    meta, schemas, channels, messages = _scan_mcap(path)
    info = meta[META_LOG]
    columns = json.loads(info["columns"])
    ids = {cid for cid, ch in channels.items() if ch.topic == info["topic"]}
    datas = [m.data for m in messages if m.channel_id in ids]
    widths: dict[str, int] = {}
    for ch in channels.values():
        if ch.id in ids and ch.schema_id in schemas:
            props = json.loads(schemas[ch.schema_id].data).get("properties", {})
            widths = {c: int(s.get("maxItems", 0)) for c, s in props.items() if s.get("type") == "array"}
    rows = json.loads(b"[" + b",".join(datas) + b"]") if datas else []
    out: dict[str, np.ndarray] = {}
    for c in columns:
        if rows:
            out[c] = np.array([r[c] for r in rows], dtype=float)
        else:
            out[c] = np.empty((0, widths[c]) if c in widths else (0,))
    return out


def read_log_metadata(path: str | Path) -> dict[str, dict[str, Any]]:
    """The metadata records of an :class:`McapLog` file: ``"forcetrack"`` (format, topic, columns,
    created), ``"run"`` (values JSON-decoded), ``"units"``, and where the run ended (not killed)
    ``"result"`` (``metrics``, ``safety``; values JSON-decoded). A CSV log has none: {}."""
    p = Path(path)
    if p.is_file():
        with p.open("rb") as fh:
            if fh.read(8) != MCAP_MAGIC:
                return {}
    meta = _scan_mcap(p)[0]
    out = {**meta, META_RUN: _decoded(meta.get(META_RUN, {})), META_UNITS: dict(meta.get(META_UNITS, {}))}
    if META_RESULT in meta:
        out[META_RESULT] = _decoded(meta[META_RESULT])
    return out


def _decoded(record: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in record.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def mcap_to_csv(mcap_path: str | Path, csv_path: str | Path) -> Path:
    """Export an MCAP log to CSV (an array column ``q`` of k values becomes ``q_0`` ... ``q_{k-1}``;
    numbers at repr precision, NaN as nan). Returns the CSV's path."""
    data = read_mcap_log(mcap_path)
    names: list[str] = []
    blocks: list[np.ndarray] = []
    for c, a in data.items():
        if a.ndim == 2:
            names += [f"{c}_{j}" for j in range(a.shape[1])]
            blocks.append(a)
        else:
            names.append(c)
            blocks.append(a[:, None])
    n = len(next(iter(data.values()))) if data else 0
    mat = np.hstack(blocks) if blocks else np.empty((n, 0))
    out = Path(csv_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(names) + "\n")
        fh.writelines(",".join(map(repr, r)) + "\n" for r in mat.tolist())
    return out


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a run log, MCAP or CSV (told apart by content), as column -> array."""
    p = Path(path)
    if not p.is_file():
        raise ForcetrackError(f"log error: no such file: {p}")
    with p.open("rb") as fh:
        head = fh.read(8)
    if head == MCAP_MAGIC:
        return read_mcap_log(p)
    if p.suffix.lower() == ".mcap":
        raise ForcetrackError(f"log error: {p} is not an MCAP file (no MCAP magic)")
    try:
        data = read_csv_log(p)
    except (ValueError, UnicodeDecodeError, IndexError) as exc:
        raise ForcetrackError(f"log error: {p} is not a forcetrack log (neither MCAP nor a numeric "
                              f"CSV with a header): {_one_line(exc)}") from None
    if "t" not in data:
        raise ForcetrackError(f"log error: {p} is not a forcetrack log (no 't' column)")
    return data


def open_log(path: str | Path, columns: Sequence[str], units: Mapping[str, str] | None = None,
             metadata: Mapping[str, Any] | None = None, **options: Any) -> "McapLog | CsvLog":
    """A run log chosen by suffix: :class:`McapLog` for .mcap (with ``units`` and ``metadata``),
    :class:`CsvLog` for .csv (which has no place for them). ``options`` go to the class
    (``flush_every``, and for MCAP ``topic``, ``background`` ...)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".mcap":
        return McapLog(p, columns, units=units, metadata=metadata, **options)
    if suffix == ".csv":
        return CsvLog(p, columns, **options)
    raise ForcetrackError(f"log error: {p}: a log file ends in .mcap or .csv, not {suffix or '(none)'!r}")
