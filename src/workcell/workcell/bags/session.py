"""A recording session: a BagWriter fed from a queue by one writer thread.

The recorder's subscription callbacks only put ``(topic, bytes, times)`` on a queue and
return; this thread writes the bag, closes a chunk at least every ``flush_interval_s``
(bounded loss on a crash) and keeps the counts. Callbacks never block on disk I/O. The
queue is bounded in bytes (``max_queue_bytes``): beyond it messages are dropped and
counted, never silently. Pure Python: no rclpy (the node is in recorder_node.py).

A full disk (ENOSPC, EFBIG past a file-size limit) or the bag's ``max_bytes`` limit stops the
session: the bag is ended at its last closed chunk (or closed as usual at the size limit), later
messages are dropped and counted, and ``stop_reason`` says why in one line; the recorder then exits.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from workcell.bags.writer import BagFullError, BagWriter, BagWriterConfig, TopicInfo
from workcell.errors import BagError


@dataclass
class SessionStats:
    """Counts of a session, per topic."""

    received: dict[str, int] = field(default_factory=dict)
    written: dict[str, int] = field(default_factory=dict)
    dropped_queue_full: dict[str, int] = field(default_factory=dict)
    flushed_messages: int = 0
    """Messages in chunks closed on disk: a crash now loses none of these."""
    flushed: dict[str, int] = field(default_factory=dict)
    """The same, per topic."""
    bytes_written: int = 0
    chunks: int = 0
    queue_peak_bytes: int = 0

    def as_dict(self) -> dict:
        return {
            "received": dict(self.received),
            "written": dict(self.written),
            "dropped_queue_full": dict(self.dropped_queue_full),
            "received_total": sum(self.received.values()),
            "written_total": sum(self.written.values()),
            "dropped_total": sum(self.dropped_queue_full.values()),
            "flushed_messages": self.flushed_messages,
            "flushed": dict(self.flushed),
            "bytes_written": self.bytes_written,
            "chunks": self.chunks,
            "queue_peak_bytes": self.queue_peak_bytes,
        }


_STOP = object()


class RecordingSession:
    """Context manager: opens the bag, runs the writer thread, finalises on exit."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        config: BagWriterConfig | None = None,
        max_queue_bytes: int = 512 * 1024 * 1024,
        status_file: str | os.PathLike[str] | None = None,
    ) -> None:
        self.bag = BagWriter(path, config)
        self.max_queue_bytes = max_queue_bytes
        self.status_file = Path(status_file) if status_file else None
        self.stats = SessionStats()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._stop_reason = ""
        self.stopped = threading.Event()
        """Set when a full disk or the size limit ended the bag (see ``stop_reason``)."""
        self._closed = False

    # --- lifecycle -------------------------------------------------------------------
    def start(self) -> RecordingSession:
        self.bag.open()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> RecordingSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> SessionStats:
        """Write everything queued, close the bag (metadata.yaml), stop the thread."""
        if self._closed:
            return self.stats
        self._closed = True
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
        try:
            self.bag.close()
        except OSError as exc:
            self._error = self._error or exc
        if self.stopped.is_set():
            self._write_status(final=True)
            return self.stats
        self.stats.flushed_messages = self.bag.messages_flushed
        self.stats.flushed = dict(self.bag.flushed_counts)
        self._write_status(final=True)
        if self._error is not None:
            raise BagError(f"{self.bag.path}: writing the bag failed: {self._error}") from None
        return self.stats

    @property
    def stop_reason(self) -> str:
        """Why the session stopped writing before it was closed (empty while it writes)."""
        return self._stop_reason

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread (disk full, ...), if any."""
        return self._error

    # --- producer side (callbacks) -----------------------------------------------------
    def add_topic(self, topic: TopicInfo) -> None:
        """Declare a topic; its channel is written before any of its messages."""
        with self._lock:
            self.stats.received.setdefault(topic.name, 0)
            self.stats.written.setdefault(topic.name, 0)
            self.stats.dropped_queue_full.setdefault(topic.name, 0)
        self._queue.put(("topic", topic))

    def submit(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> bool:
        """Queue one message (never blocks). False if dropped because the queue is full."""
        n = len(data)
        with self._lock:
            self.stats.received[topic] = self.stats.received.get(topic, 0) + 1
            if self.stopped.is_set() or self._queued_bytes + n > self.max_queue_bytes:
                self.stats.dropped_queue_full[topic] = self.stats.dropped_queue_full.get(topic, 0) + 1
                return False
            self._queued_bytes += n
            self.stats.queue_peak_bytes = max(self.stats.queue_peak_bytes, self._queued_bytes)
        self._queue.put(("msg", topic, data, log_time_ns, publish_time_ns))
        return True

    # --- writer thread ---------------------------------------------------------------
    def _run(self) -> None:
        bag = self.bag
        timeout = max(0.01, bag.config.flush_interval_s / 4)
        try:
            while True:
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                before = bag.chunks_closed
                if item is not None:
                    if item[0] == "topic":
                        bag.add_topic(item[1])
                    else:
                        _, topic, data, t_log, t_pub = item
                        bag.write(topic, data, t_log, t_pub)
                        with self._lock:
                            self._queued_bytes -= len(data)
                            self.stats.written[topic] = self.stats.written.get(topic, 0) + 1
                            self.stats.bytes_written += len(data)
                bag.maybe_flush()
                if bag.chunks_closed != before:
                    with self._lock:
                        self.stats.flushed_messages = bag.messages_flushed
                        self.stats.flushed = dict(bag.flushed_counts)
                    self.stats.chunks += 1
                    self._write_status()
        except BagFullError as exc:
            self._stop(str(exc), self.bag.close)
        except OSError as exc:
            what = os.strerror(exc.errno) if exc.errno else str(exc)
            self._stop(f"{self.bag.path}: cannot write the bag: {what}", self.bag.end_at_last_chunk)
        except BaseException as exc:  # noqa: BLE001 - re-raised in close()
            self._error = exc

    def _stop(self, reason: str, end_bag) -> None:  # noqa: ANN001
        """End the bag after a full disk / the size limit and say what it holds."""
        try:
            end_bag()
        except OSError as exc:
            reason += f"; ending the bag failed too ({exc.strerror}): `workcell bag recover` it"
        self.stats.flushed_messages = self.bag.messages_flushed
        self.stats.flushed = dict(self.bag.flushed_counts)
        self._stop_reason = f"{reason}; the bag holds the {self.bag.messages_flushed} messages written before"
        self.stopped.set()
        with self._lock:
            self._queued_bytes = 0
        while True:  # what is still queued is lost: count it, free it
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not _STOP and item[0] == "msg":
                self.stats.dropped_queue_full[item[1]] = self.stats.dropped_queue_full.get(item[1], 0) + 1

    def _write_status(self, final: bool = False) -> None:
        if self.status_file is None:
            return
        with self._lock:
            data = self.stats.as_dict()
        data["final"] = final
        data["time"] = time.time()
        tmp = self.status_file.with_suffix(self.status_file.suffix + ".tmp")
        tmp.write_text(json.dumps(data), encoding="utf-8")
        tmp.replace(self.status_file)
