"""`workcell topic` (list/info/hz/echo) and `workcell service call` against a real talker process."""

from __future__ import annotations

import signal
import subprocess

import pytest

from workcell.env import ros_environment
from workcell.launch.session import workcell_executable
from workcell.ros.topic_cmd import message_class, message_to_text

WORKCELL = workcell_executable()


def test_message_printer_and_type_lookup() -> None:
    from workcell.tools.probe_nodes import ProbeConfig, expected_messages

    img, dets = expected_messages(1_000_000_000, ProbeConfig())
    text = message_to_text(dets)
    assert "detections:  # 3 item(s)" in text and "\n- header:\n    stamp:\n      sec: 1" in text
    short = message_to_text(img)
    assert "data: [" in short and "# 921600 values" in short and len(short) < 1000
    assert message_class("sensor_msgs/msg/Image") is type(img)
    from workcell.errors import InputError

    with pytest.raises(InputError):
        message_class("nope_msgs/msg/X")
    with pytest.raises(InputError):
        message_class("Image")


def test_service_request_from_yaml() -> None:
    from workcell.errors import InputError
    from workcell.ros.service_cmd import fill_message, service_class

    cls = service_class("rcl_interfaces/srv/SetParameters")
    req = fill_message(cls.Request(), {"parameters": [{"name": "a", "value": {"type": 3, "double_value": 2}}]})
    assert req.parameters[0].name == "a" and req.parameters[0].value.double_value == 2.0
    with pytest.raises(InputError, match="no field 'nope'"):
        fill_message(cls.Request(), {"nope": 1})
    with pytest.raises(InputError, match="does not fit"):
        fill_message(cls.Request(), {"parameters": [{"name": 5}]})
    with pytest.raises(InputError):
        service_class("rcl_interfaces/msg/Log")


@pytest.mark.ros
def test_topic_list_echo_hz_against_a_talker() -> None:
    env = ros_environment()
    talker = subprocess.Popen(
        [WORKCELL, "run", "workcell", "probe_talker", "--ros-args", "-r", "__node:=topic_talker", "-p", "rate_hz:=10.0",
         "-p", "image_topic:=/topictest/image", "-p", "detections_topic:=/topictest/detections"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )

    def start(*args: str) -> subprocess.Popen:
        return subprocess.Popen([WORKCELL, "topic", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)

    try:  # the commands run side by side (each pays the interpreter + DDS start-up)
        procs = {
            "echo": start("echo", "/topictest/detections", "--once", "--wait", "30"),
            "hz": start("hz", "/topictest/image", "--duration", "2.5", "--wait", "30"),
            "missing": start("info", "/no/such/topic", "--wait", "0.5"),
        }
        procs["service"] = subprocess.Popen(
            [WORKCELL, "service", "call", "/topic_talker/get_parameters", "{names: [rate_hz, width]}", "--wait", "30"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        procs["list"] = start("list", "-t", "--wait", "8")
        out = {k: p.communicate(timeout=90) + (p.returncode,) for k, p in procs.items()}
        stdout, stderr, rc = out["echo"]
        assert rc == 0, stderr
        assert "detections:  # 3 item(s)" in stdout and "frame_id: 'world'" in stdout
        stdout, stderr, rc = out["hz"]
        assert rc == 0 and "average rate:" in stdout, stdout + stderr
        stdout, stderr, rc = out["missing"]
        assert rc == 1 and stderr.startswith("workcell: error: no topic /no/such/topic"), stderr
        assert "/topictest/image [sensor_msgs/msg/Image]" in out["list"][0].splitlines(), out["list"]
        stdout, stderr, rc = out["service"]
        assert rc == 0, stderr
        assert "double_value: 10.0" in stdout and "integer_value: 640" in stdout, stdout
    finally:
        talker.send_signal(signal.SIGINT)
        talker.wait(timeout=20)
