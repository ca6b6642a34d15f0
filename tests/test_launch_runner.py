"""workcell launch as a process manager: real child processes (plain Python scripts, no DDS).

Log prefixes, exit codes (unexpected death -> 1, on_exit: shutdown -> that code), the
SIGINT -> SIGTERM -> SIGKILL escalation, and that no process outlives the launcher, even
when the launcher itself is SIGKILLed.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

from workcell.launch.session import LaunchSession, pid_alive, workcell_executable

SCRIPT = r'''
import signal, sys, time
mode = sys.argv[1]
if mode in ("ignore_int", "ignore_all"):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
if mode == "ignore_all":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
print(f"ready {mode}", flush=True)
if mode.startswith("exit"):  # exit<code>@<seconds>
    code, _, delay = mode[4:].partition("@")
    time.sleep(float(delay or 0.3))
    sys.exit(int(code))
try:
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print("got SIGINT, bye", flush=True)
'''


def _launch_file(tmp: Path, entries: list[tuple[str, str, str]]) -> Path:
    """entries: (label, mode, extra attributes) -> a launch file of `executable:` entities."""
    script = tmp / "child.py"
    script.write_text(SCRIPT)
    lines = ["launch:"]
    for label, mode, extra in entries:
        lines.append(f"- executable: {{cmd: '{sys.executable} {script} {mode}', name: {label}{extra}}}")
    f = tmp / "t.launch.yaml"
    f.write_text("\n".join(lines) + "\n")
    return f


def _wait_gone(pids: list[int], timeout: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(pid_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if pid_alive(p)]


def test_logs_are_prefixed_and_on_exit_shutdown_sets_the_code(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("sleeper", "sleep", ""), ("quitter", "exit3", ", on_exit: shutdown")])
    with LaunchSession(f) as s:
        rc = s.wait(timeout=30)
    out = s.output
    assert rc == 3, out
    assert "[sleeper] ready sleep" in out and "[quitter] ready exit3" in out
    assert "[sleeper] got SIGINT, bye" in out  # stopped with SIGINT, cleanly
    assert not _wait_gone(list(s.child_pids().values()))


def test_a_node_dying_unexpectedly_stops_the_launch_with_code_1(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("sleeper", "sleep", ""), ("ok", "exit0@0.2", ""), ("crasher", "exit2@3.0", "")])
    with LaunchSession(f) as s:
        rc = s.wait(timeout=30)
    out = s.output
    assert rc == 1, out
    assert "crasher died unexpectedly with exit code 2" in out
    assert "ok finished (exit code 0)" in out
    assert not _wait_gone(list(s.child_pids().values()))


def test_ctrl_c_escalates_to_sigterm_and_sigkill(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("polite", "sleep", ""), ("deaf", "ignore_int", ""), ("stubborn", "ignore_all", "")])
    with LaunchSession(f, extra=["--sigint-timeout", "0.5", "--sigterm-timeout", "0.5"]) as s:
        for label in ("polite", "deaf", "stubborn"):
            s.wait_for_line(rf"^\[{label}\] ready", timeout=30)
        pids = s.child_pids()
        rc = s.stop(signal.SIGINT)
    out = s.output
    assert rc == 0, out
    assert "SIGTERM to deaf, stubborn" in out and "SIGKILL to stubborn" in out
    assert "stubborn stopped (signal SIGKILL)" in out and "deaf stopped (signal SIGTERM)" in out
    assert not _wait_gone(list(pids.values()))


def test_sigterm_to_the_launcher_stops_everything(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("a", "sleep", ""), ("b", "sleep", "")])
    with LaunchSession(f) as s:
        s.wait_for(lambda: len(s.child_pids()) == 2 and "[b] ready" in s.output and "[a] ready" in s.output, 30)
        rc = s.stop(signal.SIGTERM)
    assert rc == 0, s.output
    assert "SIGTERM received" in s.output
    assert not _wait_gone(list(s.child_pids().values()))


def test_children_die_with_a_killed_launcher(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("orphan", "ignore_int", "")])
    s = LaunchSession(f).start()
    try:
        s.wait_for_line(r"^\[orphan\] ready", timeout=30)
        pid = s.child_pids()["orphan"]
        s.proc.kill()  # SIGKILL: the launcher cannot clean up; the kernel sends SIGTERM (PDEATHSIG)
        s.proc.wait(timeout=10)
        assert not _wait_gone([pid]), "child outlived a SIGKILLed launcher"
    finally:
        s.close()


def test_respawn_restarts_a_process_that_ends(tmp_path: Path) -> None:
    f = _launch_file(tmp_path, [("phoenix", "exit4@0.1", ", respawn: true, respawn_delay: 0.2")])
    with LaunchSession(f) as s:
        s.wait_for(lambda: s.output.count("[phoenix] ready") >= 3, timeout=60)
        rc = s.stop()
    assert rc == 0, s.output
    assert "phoenix ended (exit code 4); respawning in 0.2 s" in s.output
    assert "(pid" in s.output and "respawned)" in s.output
    assert "died unexpectedly" not in s.output


def test_unknown_executable_fails_before_starting_anything(tmp_path: Path) -> None:
    f = tmp_path / "u.launch.yaml"
    f.write_text("launch:\n- node: {pkg: workcell, exec: no_such_exe}\n- node: {pkg: no_such_pkg, exec: x}\n")
    r = subprocess.run([workcell_executable(), "launch", str(f)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [
        "workcell: error: package 'workcell' has no executable 'no_such_exe'; its executables: "
        "player, probe_listener, probe_talker, recorder, workcell"
    ]
    assert "Traceback" not in r.stderr and "[launch] started" not in r.stdout
