"""Start the processes of a LaunchPlan, stream their logs, stop them cleanly.

- every process gets the workcell ROS environment (workcell.env.ros_environment) plus the
  launch file's env, runs in its own process group (so a terminal's Ctrl-C reaches only the
  launcher, which then stops the nodes in order), and is sent SIGTERM by the kernel if the
  launcher itself dies (Linux PR_SET_PDEATHSIG);
- stdout and stderr of each are streamed line by line, prefixed with ``[label]``;
- Ctrl-C / SIGTERM to the launcher: SIGINT to every node, then SIGTERM after
  ``sigint_timeout_s``, then SIGKILL after ``sigterm_timeout_s``;
- a node that exits non-zero on its own stops the launch, and the exit code is 1; a node
  with ``on_exit: shutdown`` stops the launch when it ends, and the exit code is its own;
  a node with ``respawn: true`` is started again (after ``respawn_delay``) instead.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import TextIO

from workcell.env import ros_environment
from workcell.launch.loader import LaunchPlan, NodeProcess
from workcell.launch.resolve import resolve_executable


@dataclass
class RunnerConfig:
    """sigint_timeout_s: wait after SIGINT before SIGTERM. sigterm_timeout_s: before SIGKILL.
    poll_s: how often process states are checked."""

    sigint_timeout_s: float = 5.0
    sigterm_timeout_s: float = 5.0
    poll_s: float = 0.05


def resolve_commands(plan: LaunchPlan) -> list[tuple[NodeProcess, list[str]]]:
    """argv of every process (resolving executables first, so nothing starts on an error)."""
    out = []
    for p in plan.processes:
        argv = [] if p.package is None else list(resolve_executable(p.package, p.executable).argv)
        out.append((p, p.command(argv)))
    return out


def process_environment(p: NodeProcess) -> dict[str, str]:
    env = ros_environment()
    for k in p.unset_env:
        env.pop(k, None)
    env.update(p.env)
    env.setdefault("PYTHONUNBUFFERED", "1")  # logs stream live through the pipe
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")  # line buffered
    return env


try:  # loaded here, in the parent: the child only calls prctl (no dlopen after fork)
    _LIBC = ctypes.CDLL("libc.so.6", use_errno=True) if sys.platform.startswith("linux") else None
except OSError:
    _LIBC = None


def _pdeathsig() -> None:  # runs in the child between fork and exec
    if _LIBC is not None:
        _LIBC.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


class _Proc:
    def __init__(self, spec: NodeProcess, argv: list[str], out: TextIO, lock: threading.Lock) -> None:
        self.spec, self.argv, self.out, self.lock = spec, argv, out, lock
        self.popen = subprocess.Popen(
            argv,
            env=process_environment(spec),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_pdeathsig if _LIBC is not None else None,  # noqa: PLW1509
        )
        self.reader = threading.Thread(target=self._pump, daemon=True)
        self.reader.start()
        self.reported = False

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        prefix = f"[{self.spec.label}] "
        broken = False
        for raw in iter(self.popen.stdout.readline, b""):
            if broken:  # keep draining, or the child blocks on a full pipe
                continue
            line = raw.decode("utf-8", "replace").rstrip("\n")
            with self.lock:
                try:
                    self.out.write(prefix + line + "\n")
                    self.out.flush()
                except (BrokenPipeError, ValueError, OSError):
                    broken = True

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass


class Launcher:
    """Runs a plan. ``run()`` blocks until every process has ended; returns the exit code."""

    def __init__(self, plan: LaunchPlan, config: RunnerConfig | None = None, out: TextIO | None = None) -> None:
        self.plan = plan
        self.config = config or RunnerConfig()
        self.out = out or sys.stdout
        self.lock = threading.Lock()
        self.procs: list[_Proc] = []
        self.stop_requested = threading.Event()
        self._respawn_at: dict[int, float] = {}  # id(_Proc) -> monotonic time of its restart
        self.stop_reason = ""

    def log(self, text: str) -> None:
        with self.lock:
            try:
                self.out.write(f"[launch] {text}\n")
                self.out.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass  # our stdout is gone (e.g. `| head`): keep supervising

    def request_stop(self, reason: str) -> None:
        if not self.stop_requested.is_set():
            self.stop_reason = reason
            self.stop_requested.set()

    def _on_signal(self, signum: int, frame: object) -> None:  # noqa: ARG002
        name = signal.Signals(signum).name
        if self.stop_requested.is_set():
            self.log(f"{name} again: sending SIGKILL to the remaining processes")
            for p in self.procs:
                p.signal(signal.SIGKILL)
            return
        self.request_stop(f"{name} received")

    def run(self) -> int:
        commands = resolve_commands(self.plan)  # raises before anything starts
        for w in self.plan.warnings:
            self.log(f"warning: {w}")
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                handlers[s] = signal.signal(s, self._on_signal)
        code = 0
        try:
            for spec, argv in commands:
                try:
                    proc = _Proc(spec, argv, self.out, self.lock)
                except OSError as exc:
                    self.log(f"cannot start {spec.label} ({argv[0]}): {exc.strerror}")
                    code = 1
                    self.request_stop(f"{spec.label} failed to start")
                    break
                self.procs.append(proc)
                self.log(f"started {spec.label} (pid {proc.popen.pid})")
            code = max(code, self._supervise())
        finally:
            self._stop_all()
            for s, h in handlers.items():
                signal.signal(s, h)
            for p in self.procs:
                p.reader.join(timeout=2.0)
        return code

    def _supervise(self) -> int:
        code = 0
        while not self.stop_requested.is_set():
            alive = 0
            for p in self.procs:
                rc = p.popen.poll()
                if rc is None:
                    alive += 1
                    continue
                if p.reported:
                    continue
                p.reported = True
                if p.spec.respawn and p.spec.on_exit != "shutdown":
                    self.log(f"{p.spec.label} ended ({_describe_rc(rc)}); respawning in {p.spec.respawn_delay_s:g} s")
                    self._respawn_at[id(p)] = time.monotonic() + p.spec.respawn_delay_s
                    continue
                if p.spec.on_exit == "shutdown":
                    self.log(f"{p.spec.label} exited with code {rc} (on_exit: shutdown)")
                    code = rc if rc >= 0 else 128 - rc
                    self.request_stop(f"{p.spec.label} ended")
                elif rc != 0:
                    self.log(f"error: {p.spec.label} died unexpectedly with {_describe_rc(rc)}; stopping the launch")
                    code = 1
                    self.request_stop(f"{p.spec.label} died")
                else:
                    self.log(f"{p.spec.label} finished (exit code 0)")
            now = time.monotonic()
            for i, p in enumerate(self.procs):
                due = self._respawn_at.get(id(p))
                if due is not None and now >= due and not self.stop_requested.is_set():
                    del self._respawn_at[id(p)]
                    try:
                        self.procs[i] = _Proc(p.spec, p.argv, self.out, self.lock)
                    except OSError as exc:
                        self.log(f"cannot respawn {p.spec.label}: {exc.strerror}")
                        code = 1
                        self.request_stop(f"{p.spec.label} failed to respawn")
                        break
                    self.log(f"started {p.spec.label} (pid {self.procs[i].popen.pid}, respawned)")
            alive = sum(p.popen.poll() is None for p in self.procs) + len(self._respawn_at)
            if alive == 0 and all(p.reported for p in self.procs) and not self.stop_requested.is_set():
                self.request_stop("all processes ended")
                break
            time.sleep(self.config.poll_s)
        return code

    def _wait(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.popen.poll() is not None for p in self.procs):
                return True
            time.sleep(self.config.poll_s)
        return all(p.popen.poll() is not None for p in self.procs)

    def _stop_all(self) -> None:
        running = [p for p in self.procs if p.popen.poll() is None]
        if not running:
            return
        self.log(f"{self.stop_reason or 'stopping'}: sending SIGINT to {', '.join(p.spec.label for p in running)}")
        for p in running:
            p.signal(signal.SIGINT)
        if self._wait(self.config.sigint_timeout_s):
            self._report_stopped()
            return
        running = [p for p in self.procs if p.popen.poll() is None]
        self.log(f"still running after {self.config.sigint_timeout_s:g} s: SIGTERM to {', '.join(p.spec.label for p in running)}")
        for p in running:
            p.signal(signal.SIGTERM)
        if self._wait(self.config.sigterm_timeout_s):
            self._report_stopped()
            return
        running = [p for p in self.procs if p.popen.poll() is None]
        self.log(f"still running after SIGTERM: SIGKILL to {', '.join(p.spec.label for p in running)}")
        for p in running:
            p.signal(signal.SIGKILL)
        for p in running:
            try:
                p.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.log(f"{p.spec.label} (pid {p.popen.pid}) did not die after SIGKILL")
        self._report_stopped()

    def _report_stopped(self) -> None:
        for p in self.procs:
            if not p.reported and p.popen.poll() is not None:
                p.reported = True
                self.log(f"{p.spec.label} stopped ({_describe_rc(p.popen.returncode)})")


def _describe_rc(rc: int) -> str:
    if rc < 0:
        try:
            return f"signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"signal {-rc}"
    return f"exit code {rc}"
