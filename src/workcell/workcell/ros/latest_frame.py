"""The perception nodes' worker: run the model on the newest frame only, on its own thread.

A camera callback must return at once, and a model that takes longer than a frame period must not
build a queue (the output would lag further behind the camera with every frame). ``LatestFrameWorker``
holds at most one pending frame: ``submit`` replaces a frame the worker has not started yet, and the
replaced frame is counted as a drop on the node's ``NodeStats``. The worker thread takes the pending
frame and calls ``process(frame)``; a project error (``WorkcellError``: bad input) is logged as a
warning and counted as a rejected input, any other exception is logged as an error and counted the
same way, and the worker goes on with the next frame. rclpy-free (the logger is anything with
``warning`` and ``error``), so it is unit tested without a ROS graph.

    self.worker = LatestFrameWorker(self._process, self.stats, self.get_logger(), name="apex_worker")
    self.worker.start()
    ...
    def _on_image(self, msg):            # subscription callback
        self.stats.frame_in()
        self.worker.submit(msg)
    ...
    self.worker.stop()                   # in destroy_node (or a lifecycle deactivate)
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

from workcell.errors import WorkcellError
from workcell.ros.diagnostics import NodeStats
from workcell.ros.runner import context_is_down

T = TypeVar("T")


class Logger(Protocol):
    """What the worker needs of a logger (an rclpy node's ``get_logger()`` is one)."""

    def warning(self, message: str) -> object: ...

    def error(self, message: str) -> object: ...


class LatestFrameWorker(Generic[T]):
    """Calls ``process(frame)`` on a worker thread for the newest submitted frame only.

    process: the per-frame work (conversion, model, publishing); runs on the worker thread only.
    stats: counts drops (a pending frame replaced by a newer one) and rejected frames.
    logger: reports rejected frames (warning) and failures (error). name: the thread's name.
    what: names the model in failure messages ("APEX failed on a frame: ...").
    """

    def __init__(
        self,
        process: Callable[[T], None],
        stats: NodeStats,
        logger: Logger,
        name: str = "frame_worker",
        what: str = "the model",
    ) -> None:
        self.process = process
        self.stats = stats
        self.logger = logger
        self.name = name
        self.what = what
        self._cv = threading.Condition()
        self._pending: T | None = None
        self._has_pending = False
        self._stop = False
        self._thread: threading.Thread | None = None

    # --- control ----------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the worker thread (no-op while it runs)."""
        with self._cv:
            if self._thread is not None and self._thread.is_alive():
                return
            self._stop = False
            self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the worker: a frame being processed finishes, a pending one is discarded."""
        with self._cv:
            self._stop = True
            self._pending, self._has_pending = None, False
            self._cv.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=timeout_s)

    @property
    def running(self) -> bool:
        """Whether the worker thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    # --- frames ---------------------------------------------------------------------------------------
    def submit(self, frame: T) -> bool:
        """Make ``frame`` the next one to process; True when it replaced a pending frame (counted as a drop)."""
        with self._cv:
            replaced = self._has_pending
            if replaced:
                self.stats.drop()  # the worker is busy: keep only the latest frame
            self._pending, self._has_pending = frame, True
            self._cv.notify()
        return replaced

    def _take(self) -> tuple[bool, T | None]:
        with self._cv:
            while not self._has_pending and not self._stop:
                self._cv.wait(0.5)
            if self._stop:
                return False, None
            frame, self._pending, self._has_pending = self._pending, None, False
            return True, frame

    def _loop(self) -> None:
        while True:
            ok, frame = self._take()
            if not ok:
                return
            try:
                self.process(frame)  # type: ignore[arg-type]
            except WorkcellError as exc:
                self.logger.warning(f"frame rejected: {self.stats.rejected(exc)}")
            except Exception as exc:  # noqa: BLE001 - a node keeps running; reported on /diagnostics
                if context_is_down(exc):
                    return  # the process is ending: the frame's outputs have nowhere to go
                self.logger.error(f"{self.what} failed on a frame: {self.stats.rejected(exc)}")
