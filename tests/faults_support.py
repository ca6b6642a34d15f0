"""What the fault-injection tests (tests/test_faults_*.py) share: processes started as a user starts them
(``workcell run``, ``workcell record``, ``workcell play``), each with its own log file, and a probe node in
the test process that watches topics and /diagnostics over real DDS from a background executor thread."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from workcell.env import ros_environment

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = REPO / "ros_ws" / "config"
CHECKPOINT = Path(os.environ.get("DREAMUP3D_TEST_CHECKPOINT", REPO / "models" / "dreamup3d_cpu" / "model.pt"))


class Proc:
    """A child process with its output in ``log`` (a file: a killed child leaves its last lines)."""

    def __init__(
        self,
        argv: list[str],
        log: Path,
        env: dict[str, str] | None = None,
        preexec_fn: Callable[[], None] | None = None,
    ) -> None:
        self.argv, self.log = argv, log
        self._out = open(log, "ab")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            argv, stdout=self._out, stderr=subprocess.STDOUT, env=env or ros_environment(), preexec_fn=preexec_fn
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def tail(self, n: int = 30) -> str:
        return f"--- {self.log.name} ---\n" + "\n".join(self.text().splitlines()[-n:])

    def kill(self) -> None:
        """SIGKILL: no clean-up runs in the child."""
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        if self.alive():
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(10)
        self._out.close()
        return rc


def workcell_run(
    package: str, executable: str, params: dict[str, object], log: Path, params_file: Path | None = None, name: str = ""
) -> Proc:
    """``workcell run PACKAGE EXECUTABLE --ros-args [--params-file F] -p k:=v ...`` in its own process."""
    argv = [str(BIN / "workcell"), "run", package, executable, "--ros-args"]
    if name:
        argv += ["-r", f"__node:={name}"]
    if params_file is not None:
        argv += ["--params-file", str(params_file)]
    for k, v in params.items():
        argv += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    return Proc(argv, log)


def sim_bridge(log: Path, **params: object) -> Proc:
    """The simulated workcell: small frames, no ground truth unless asked, real time."""
    p = {
        "resolution": "320x240",
        "rate_hz": 5.0,
        "real_time_factor": 1.0,
        "object_count": 2,
        "scene_seed": 3,
        "noise": False,
        "publish_ground_truth": False,
        "render_threads": 1,
    }
    p.update(params)
    return workcell_run("sim_bridge", "sim_bridge", p, log, CONFIG / "sim_bridge.yaml")


def dreamup3d(log: Path, **params: object) -> Proc:
    """The DreamUp3D perception node with its shipped parameter file and checkpoint."""
    p: dict[str, object] = {"checkpoint": str(CHECKPOINT), "threads": 1}
    p.update(params)
    return workcell_run("dreamup3d_perception", "dreamup3d_perception", p, log, CONFIG / "dreamup3d.yaml")


class Probe:
    """An rclpy node in this process, spun in a background thread, that records what it sees.

    ``arrivals[topic]``: (monotonic arrival time, header stamp ns) of each message of a watched topic;
    ``diags``: (monotonic time, status name, level, message, {key: value}) of every /diagnostics status."""

    def __init__(self, name: str = "fault_probe") -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from workcell import constants as C
        from workcell.env import apply_ros_environment
        from workcell.ros.qos import reliable_qos

        apply_ros_environment()
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.arrivals: dict[str, list[tuple[float, int]]] = {}
        self.latest: dict[str, object] = {}
        self.diags: list[tuple[float, str, int, str, dict[str, str]]] = []
        self.node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, self._on_diag, reliable_qos(50))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context is going down
                if self._stop.is_set():
                    return
                raise

    def _on_diag(self, msg) -> None:  # noqa: ANN001
        now = time.monotonic()
        with self.lock:
            for s in msg.status:
                self.diags.append(
                    (
                        now,
                        s.name,
                        ord(s.level) if isinstance(s.level, bytes) else int(s.level),
                        s.message,
                        {kv.key: kv.value for kv in s.values},
                    )
                )

    def watch(self, topic: str, msg_type: type, qos=None) -> None:  # noqa: ANN001
        """Keep the arrival time and header stamp of every message on ``topic``."""
        from workcell.ros.conversions import stamp_to_ns
        from workcell.ros.qos import sensor_qos

        def cb(m) -> None:  # noqa: ANN001
            with self.lock:
                stamp = stamp_to_ns(m.header.stamp) if hasattr(m, "header") else 0
                self.arrivals.setdefault(topic, []).append((time.monotonic(), stamp))
                self.latest[topic] = m

        self.node.create_subscription(msg_type, topic, cb, qos or sensor_qos())

    def count(self, topic: str, after: float = 0.0) -> int:
        with self.lock:
            return sum(1 for t, _ in self.arrivals.get(topic, []) if t > after)

    def first_after(self, topic: str, after: float) -> float | None:
        with self.lock:
            return next((t for t, _ in self.arrivals.get(topic, []) if t > after), None)

    def statuses(self, name_part: str, after: float = 0.0) -> list[tuple[float, str, int, str, dict[str, str]]]:
        with self.lock:
            return [d for d in self.diags if name_part in d[1] and d[0] > after]

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def wait_until(pred: Callable[[], object], timeout: float, what: str, *procs: Proc, poll: float = 0.05) -> float:
    """Poll ``pred`` until true; returns the monotonic time it held. AssertionError with the logs on timeout or when
    one of ``procs`` died."""
    deadline = time.monotonic() + timeout
    while True:
        if pred():
            return time.monotonic()
        dead = [p for p in procs if not p.alive()]
        if dead or time.monotonic() > deadline:
            why = (
                f"{dead[0].argv[1:4]} exited with {dead[0].proc.returncode}" if dead else f"not within {timeout:.0f} s"
            )
            raise AssertionError(f"{what}: {why}\n" + "\n".join(p.tail() for p in procs))
        time.sleep(poll)


def is_stale(status: tuple[float, str, int, str, dict[str, str]]) -> bool:
    """A /diagnostics status that reports stale input: level WARN or worse (or STALE) and the word 'stale'."""
    _, _, level, message, values = status
    return level >= 1 and ("stale" in message.lower() or any("stale" in str(v).lower() for v in values.values()))
