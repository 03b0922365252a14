"""Reading rosbag2 recordings (MCAP or sqlite3 directories, bare .mcap / .db3 files) and
writing MCAP rosbag2 output, without a ROS runtime (rosbags + mcap).

Reading is robust: a recording whose MCAP file is truncated or partly corrupt (no
summary section, a cut-off record) is read sequentially with the ``mcap`` stream
reader as far as it goes, and what could not be read is reported, not hidden.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import StoragePlugin


class BagError(RuntimeError):
    """A recording that cannot be used; the message names the path and the problem."""


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int
    msgdef: str = ""
    rihs01: str = ""
    qos: list = field(default_factory=list)  # offered_qos_profiles (rosbags Qos), as recorded


@dataclass
class ReadReport:
    """What reading got through: message counts, and anything skipped with the reason."""

    messages: int = 0
    skipped: list[str] = field(default_factory=list)
    recovered: bool = False  # the sequential MCAP fallback was used

    @property
    def complete(self) -> bool:
        return not self.skipped


@dataclass
class RawMessage:
    topic: str
    msgtype: str
    log_time: int  # ns, the recording's receive time
    data: bytes  # CDR


def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path] if path.suffix == ".mcap" else []
    return sorted(path.glob("*.mcap"))


class BagReader:
    """Open a recording for reading. ``topics`` and ``messages`` work the same for intact
    and damaged recordings; ``report`` says what could not be read."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.report = ReadReport()
        if not self.path.exists():
            raise BagError(f"{self.path}: no such file or directory")
        self._reader: Reader | None = None
        self._fallback: list[Path] = []
        try:
            r = Reader(self.path)
            r.open()
            self._reader = r
        except Exception as exc:  # rosbags raises several types; all mean "not readable as a whole"
            files = _mcap_files(self.path)
            if not files or not self._probe_mcap(files[0]):
                kind = "directory" if self.path.is_dir() else "file"
                raise BagError(f"{self.path}: not a readable rosbag2 recording ({kind}): {exc}") from None
            self._fallback = files
            self.report.recovered = True
            self.report.skipped.append(f"index unreadable ({type(exc).__name__}: {exc}); read sequentially")
        self._topics = self._scan_topics()

    @staticmethod
    def _probe_mcap(path: Path) -> bool:
        with open(path, "rb") as fh:
            return fh.read(8) == b"\x89MCAP0\r\n"

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- topics ---------------------------------------------------------------------------
    def _scan_topics(self) -> dict[str, TopicInfo]:
        if self._reader is not None:
            out = {}
            for c in self._reader.connections:
                qos = list(getattr(c.ext, "offered_qos_profiles", None) or [])
                t = out.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0, c.msgdef.data, c.digest, qos))
                t.count += c.msgcount
            return out
        out: dict[str, TopicInfo] = {}
        for m in self._iter_fallback(count_only=True):
            t = out.setdefault(m.topic, TopicInfo(m.topic, m.msgtype, 0))
            t.count += 1
        return out

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return self._topics

    @property
    def duration_s(self) -> float:
        if self._reader is not None:
            return self._reader.duration / 1e9 if self._reader.message_count else 0.0
        times = [m.log_time for m in self._iter_fallback(count_only=True)]
        return (max(times) - min(times)) / 1e9 if times else 0.0

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    # ---- messages -------------------------------------------------------------------------
    def messages(self, topics: list[str] | None = None, start_ns: int | None = None) -> Iterator[RawMessage]:
        """Messages in log-time order (as stored), optionally only ``topics``; damage ends the
        stream early with a note in ``report.skipped``."""
        wanted = set(topics) if topics else None
        if self._reader is not None:
            conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
            if not conns:
                return
            it = self._reader.messages(connections=conns, start=start_ns)
            while True:
                try:
                    conn, t, data = next(it)
                except StopIteration:
                    return
                except Exception as exc:
                    self.report.skipped.append(f"stopped after {self.report.messages} messages: "
                                               f"{type(exc).__name__}: {exc}")
                    return
                self.report.messages += 1
                yield RawMessage(conn.topic, conn.msgtype, t, bytes(data))
        else:
            for m in self._iter_fallback():
                if (wanted is None or m.topic in wanted) and (start_ns is None or m.log_time >= start_ns):
                    self.report.messages += 1
                    yield m

    def _iter_fallback(self, count_only: bool = False) -> Iterator[RawMessage]:
        for f in self._fallback:
            problems: list[str] = []
            yield from walk_mcap(f, problems, count_only)
            if not count_only:
                self.report.skipped.extend(problems)


_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06


class _Buf:
    """Little-endian field reader over a bytes object; raises EOFError past the end."""

    def __init__(self, data: bytes, pos: int = 0):
        self.d, self.p = data, pos

    def take(self, n: int) -> bytes:
        if self.p + n > len(self.d):
            raise EOFError
        out = self.d[self.p:self.p + n]
        self.p += n
        return out

    def u(self, n: int) -> int:
        return int.from_bytes(self.take(n), "little")

    def s(self) -> str:
        return self.take(self.u(4)).decode("utf-8", "replace")


def _partial_decompress(compression: str, data: bytes) -> bytes:
    """As much of a (possibly cut-off) compressed chunk as can be decoded."""
    if compression == "":
        return data
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except Exception:
        return b""
    return b""


def walk_mcap(path: Path, problems: list[str], count_only: bool = False) -> Iterator[RawMessage]:
    """Read an MCAP file record by record, without its index, as far as it is intact.

    Used for truncated or partly corrupt files: a cut-off chunk still yields the messages
    that lie wholly inside its readable (decompressed) prefix. Stops at the first damage
    and appends a note to ``problems``.
    """
    data = Path(path).read_bytes()
    if not data.startswith(_MAGIC):
        problems.append(f"{Path(path).name}: no MCAP magic")
        return
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}

    def records(buf: _Buf, end: int, where: str) -> Iterator[RawMessage]:
        while buf.p < end:
            start = buf.p
            try:
                op, length = buf.u(1), buf.u(8)
                body = _Buf(buf.take(length)) if op != _OP_CHUNK or buf.p + length <= end else None
            except EOFError:
                problems.append(f"{where}: record at byte {start} is cut off; the rest is unreadable")
                return
            if op == _OP_CHUNK:
                if body is None:  # cut-off chunk: salvage its readable part
                    body = _Buf(buf.d[buf.p:end])
                    buf.p = end
                    problems.append(f"{where}: chunk at byte {start} is cut off; reading what remains of it")
                try:
                    body.take(8 + 8 + 8 + 4)
                    comp = body.s()
                    rec_len = body.u(8)
                except EOFError:
                    return
                inner = _partial_decompress(comp, body.d[body.p:body.p + rec_len])
                yield from records(_Buf(inner), len(inner), f"{where} chunk@{start}")
                continue
            try:
                if op == _OP_SCHEMA:
                    sid = body.u(2)
                    schemas[sid] = body.s()
                elif op == _OP_CHANNEL:
                    cid, sid = body.u(2), body.u(2)
                    channels[cid] = (body.s(), schemas.get(sid, ""))
                elif op == _OP_MESSAGE:
                    cid, _seq, log_time, _pub = body.u(2), body.u(4), body.u(8), body.u(8)
                    if cid in channels:
                        topic, msgtype = channels[cid]
                        yield RawMessage(topic, msgtype, log_time, b"" if count_only else body.d[body.p:])
            except EOFError:
                problems.append(f"{where}: malformed record at byte {start}")
                return

    yield from records(_Buf(data, len(_MAGIC)), len(data), Path(path).name)


class AtomicBagWriter:
    """An MCAP rosbag2 written under a temporary name and moved into place on ``close``,
    so ``out`` is either absent or a complete, finalised recording."""

    def __init__(self, out: str | os.PathLike, typestore):
        self.out = Path(out)
        if self.out.exists():
            raise BagError(f"{self.out}: exists already, not overwriting")
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.", dir=self.out.parent))
        self.store = typestore
        self.writer = Writer(self._tmp / self.out.name, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def connection(self, topic: str, msgtype: str, msgdef: str = "", rihs01: str = "", qos=()):
        """The topic's connection, created on first use (``qos``: offered_qos_profiles to record)."""
        if topic not in self.conns:
            if msgdef and rihs01:
                self.conns[topic] = self.writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                                               offered_qos_profiles=list(qos))
            else:
                self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store,
                                                               offered_qos_profiles=list(qos))
            self.counts[topic] = 0
        return self.conns[topic]

    def write_raw(self, topic: str, msgtype: str, log_time: int, data: bytes, msgdef: str = "",
                  rihs01: str = "", qos=()) -> None:
        self.writer.write(self.connection(topic, msgtype, msgdef, rihs01, qos), log_time, data)
        self.counts[topic] += 1

    def write(self, topic: str, msgtype: str, log_time: int, msg) -> None:
        self.write_raw(topic, msgtype, log_time, bytes(self.store.serialize_cdr(msg, msgtype)))

    def close(self) -> Path:
        self.writer.close()
        os.replace(self._tmp / self.out.name, self.out)
        shutil.rmtree(self._tmp, ignore_errors=True)
        return self.out

    def abort(self) -> None:
        try:
            self.writer.close()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)
