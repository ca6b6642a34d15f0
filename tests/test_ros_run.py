"""`workcell run`: ament-index resolution, clean errors, and a real node run through it."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from workcell.env import ros_environment
from workcell.launch.resolve import ExecutableNotFound, list_executables, resolve_executable
from workcell.launch.session import workcell_executable

WORKCELL = workcell_executable()


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([WORKCELL, *args], capture_output=True, text=True, timeout=60, env=ros_environment())


def test_resolution_only_finds_executables_of_that_package() -> None:
    exe = resolve_executable("workcell", "probe_talker")
    assert exe.source == "entry_point" and Path(exe.argv[0]).name == "probe_talker"
    assert "probe_talker" in list_executables("workcell")
    # sim_bridge's console script is its own; workcell's scripts are not sim_bridge's
    assert "probe_talker" not in list_executables("sim_bridge")
    with pytest.raises(ExecutableNotFound, match="its executables: sim_bridge"):
        resolve_executable("sim_bridge", "probe_talker")
    # colcon-style lib/<package>/<exe> of a package from the wheels
    lib = resolve_executable("rosidl_adapter", "msg2idl.py")
    assert lib.source == "lib" and "/lib/rosidl_adapter/" in lib.argv[0]


def test_unknown_package_and_executable_fail_with_one_line() -> None:
    r = _run("run", "workcel", "probe_talker")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "package 'workcel' not found" in line and "did you mean workcell" in line
    r = _run("run", "workcell", "nope")
    assert r.returncode == 1 and r.stderr.strip().endswith("its executables: player, probe_listener, probe_talker, recorder, workcell")
    r = _run("run", "workcell")
    assert r.returncode == 2 and "expected <package> <executable>" in r.stderr
    r = _run("run", "--list", "workcell")
    assert r.returncode == 0 and "probe_talker" in r.stdout.split()
    r = _run("run", "--help")
    assert r.returncode == 0 and "ament index" in r.stdout


def test_exit_code_of_the_executable_is_returned() -> None:
    # a bad parameter makes the node refuse to start: one-line error, non-zero code, no traceback
    r = _run("run", "workcell", "probe_talker", "--ros-args", "-p", "width:=-5")
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr


@pytest.mark.ros
def test_run_probe_nodes_with_remapped_names(tmp_path: Path) -> None:
    result = tmp_path / "result.json"
    topics = ["-p", "image_topic:=/runtest/image", "-p", "detections_topic:=/runtest/detections"]
    env = ros_environment()
    talker = subprocess.Popen(
        [WORKCELL, "run", "workcell", "probe_talker", "--ros-args", "-r", "__node:=x", "-p", "rate_hz:=20.0", *topics],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    listener = subprocess.Popen(
        [WORKCELL, "run", "workcell", "probe_listener", "--ros-args", "-r", "__node:=y", "-r", "__ns:=/runtest",
         "-p", f"result_path:={result}", "-p", "expect_count:=5", *topics],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        # `workcell run` execs the node: the pid we started is the node process itself
        for p, exe in ((talker, "probe_talker"), (listener, "probe_listener")):
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                cmdline = Path(f"/proc/{p.pid}/cmdline").read_bytes().split(b"\0")
                if any(c.endswith(exe.encode()) for c in cmdline):
                    break
                time.sleep(0.05)
            else:
                pytest.fail(f"{exe} was not exec'd in place: {cmdline}")
        deadline = time.monotonic() + 60
        summary: dict = {}
        while time.monotonic() < deadline:
            if result.exists():
                summary = json.loads(result.read_text())
                if summary.get("done"):
                    break
            assert talker.poll() is None and listener.poll() is None
            time.sleep(0.2)
        assert summary.get("done"), summary
        assert summary["node"] == "/runtest/y"
    finally:
        for p in (talker, listener):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        outs = [p.communicate(timeout=20)[0] for p in (talker, listener)]
    assert talker.returncode == 0 and listener.returncode == 0, outs
    assert "[x]" in outs[0]  # the node name came from -r __node:=x
    assert "Traceback" not in outs[0] + outs[1]


def test_shutdown_race_is_a_normal_end_only_after_shutdown_or_sigint() -> None:
    """`workcell.ros.runner.shutdown_race`: a RuntimeError from rclpy's spin is a normal end once the context is
    shut down (the RCLError "context is not valid" race seen in `workcell record`) or SIGINT has arrived; with the
    context alive it stays an error, and other exceptions always do."""
    import threading

    import rclpy

    from workcell.ros.runner import shutdown_race

    if rclpy.ok():
        pytest.skip("the default rclpy context is in use in this process")
    assert shutdown_race(RuntimeError("failed to initialize wait set: the given context is not valid"))
    assert not shutdown_race(ValueError("x"))
    rclpy.init()
    try:
        assert not shutdown_race(RuntimeError("Unable to convert call argument '0' to Python object"))
        sigint = threading.Event()
        sigint.set()
        assert shutdown_race(RuntimeError("x"), sigint)
    finally:
        rclpy.try_shutdown()
    assert shutdown_race(RuntimeError("x"))
