"""Run ``workcell launch`` as a child process and watch it (for tests, demos and tools).

    from workcell.launch.session import LaunchSession
    with LaunchSession("ros_ws/launch/probe.launch.yaml", {"result_path": str(path)}) as s:
        s.wait_for(path.exists, timeout=60)        # TimeoutError with the log tail
        rc = s.stop()                              # SIGINT (like Ctrl-C), wait, exit code
    s.output                                       # the whole prefixed log
    s.child_pids()                                 # node pids, from the "[launch] started" lines

The child is ``<venv>/bin/workcell launch FILE name:=value ...`` with the workcell ROS
environment; leaving the ``with`` block stops it if still running and kills any node
process it reported that is still alive.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from workcell.env import ros_environment

_STARTED = re.compile(r"^\[launch\] started (\S+) \(pid (\d+)\)")


def workcell_executable() -> str:
    """The ``workcell`` console script of this interpreter's environment."""
    return str(Path(sys.executable).parent / "workcell")


def pid_alive(pid: int) -> bool:
    """Whether a process exists (and is not a zombie)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


class LaunchSession:
    """A running ``workcell launch``; its output is collected in a background thread.

    file: launch file. args: launch arguments. extra: more CLI options (e.g. ["--sigint-timeout", "2"]).
    env: environment (default: workcell.env.ros_environment()). echo: also print the log lines.
    """

    def __init__(
        self,
        file: str | Path,
        args: Mapping[str, str] | None = None,
        extra: list[str] | None = None,
        env: Mapping[str, str] | None = None,
        echo: bool = False,
    ) -> None:
        self.argv = [workcell_executable(), "launch", *(extra or []), str(file)]
        self.argv += [f"{k}:={v}" for k, v in (args or {}).items()]
        self.env = dict(ros_environment() if env is None else env)
        self.echo = echo
        self._lines: list[str] = []
        self._lock = threading.Lock()
        self.proc: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> LaunchSession:
        self.proc = subprocess.Popen(
            self.argv, env=self.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()
        return self

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            with self._lock:
                self._lines.append(line)
            if self.echo:
                print(line, flush=True)

    def __enter__(self) -> LaunchSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Send ``sig`` to ``workcell launch`` (only to it, as a terminal's Ctrl-C would) and wait."""
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(timeout=10)
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        return rc

    def wait(self, timeout: float) -> int:
        """Wait for the launch to end by itself; TimeoutError (with the log tail) otherwise."""
        assert self.proc is not None
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"workcell launch still running after {timeout} s\n{self.tail()}") from None
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        return rc

    def close(self) -> None:
        """Stop the launch if it runs, then SIGKILL any node process it started that is left."""
        if self.proc is not None and self.proc.poll() is None:
            self.stop(signal.SIGINT, timeout=20.0)
        for pid in self.child_pids().values():
            if pid_alive(pid):
                try:
                    os.killpg(pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass

    # --- watching ---------------------------------------------------------------------------
    @property
    def output(self) -> str:
        with self._lock:
            return "\n".join(self._lines)

    def lines(self) -> list[str]:
        with self._lock:
            return list(self._lines)

    def tail(self, n: int = 40) -> str:
        return "\n".join(self.lines()[-n:])

    def child_pids(self) -> dict[str, int]:
        """{label: pid} of the processes the launcher reported as started."""
        out = {}
        for line in self.lines():
            m = _STARTED.match(line)
            if m:
                out[m.group(1)] = int(m.group(2))
        return out

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stack_running(self) -> bool:
        """The launcher and every node process it reported as started are still alive."""
        return self.running() and all(pid_alive(p) for p in self.child_pids().values())

    def wait_for(self, predicate: Callable[[], bool], timeout: float, poll_s: float = 0.1) -> None:
        """Wait until ``predicate()`` is true; TimeoutError with the log tail if not, or if the launch ended."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            if not self.running():
                if predicate():
                    return
                raise TimeoutError(f"workcell launch ended (rc {self.proc.returncode}) first\n{self.tail()}")  # type: ignore[union-attr]
            time.sleep(poll_s)
        raise TimeoutError(f"condition not met within {timeout} s\n{self.tail()}")

    def wait_for_line(self, pattern: str, timeout: float) -> str:
        """Wait for a log line matching the regular expression ``pattern``; returns it."""
        rx = re.compile(pattern)
        found: list[str] = []

        def hit() -> bool:
            for line in self.lines():
                if rx.search(line):
                    found.append(line)
                    return True
            return False

        self.wait_for(hit, timeout)
        return found[0]
