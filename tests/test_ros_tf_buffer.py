"""workcell.ros.tf_buffer: composing the frame tree, lookups at a time, TF messages."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.geometry import quaternion_from_yaw
from workcell.records import Pose
from workcell.ros import conversions as cv
from workcell.ros.tf_buffer import TfBuffer, TransformError

# --- TF buffer ----------------------------------------------------------------------------


def _T(xyz, yaw=0.0) -> np.ndarray:  # noqa: ANN001
    return Pose(np.asarray(xyz, float), quaternion_from_yaw(yaw)).matrix()


def test_tf_buffer_composes_the_tree() -> None:
    buf = TfBuffer()
    T_w_base = _T([0.5, 0, 0], 0.3)
    T_w_link = _T([0.2, 0.1, 0.8], 1.0)
    T_link_opt = _T([0.0, 0.015, 0.0], -0.5)
    buf.set_transform(T_w_base, "world", "panda_link0", 0, static=True)
    buf.set_transform(T_w_link, "world", "camera_link", 0, static=True)
    buf.set_transform(T_link_opt, "/camera_link", "camera_color_optical_frame", 0, static=True)
    np.testing.assert_allclose(buf.lookup("world", "camera_color_optical_frame"), T_w_link @ T_link_opt, atol=1e-12)
    np.testing.assert_allclose(buf.lookup("camera_color_optical_frame", "world"),
                               np.linalg.inv(T_w_link @ T_link_opt), atol=1e-12)
    # across branches: base <- optical = inv(T_w_base) @ T_w_link @ T_link_opt
    np.testing.assert_allclose(buf.lookup("panda_link0", "camera_color_optical_frame"),
                               np.linalg.inv(T_w_base) @ T_w_link @ T_link_opt, atol=1e-12)
    np.testing.assert_array_equal(buf.lookup("world", "world"), np.eye(4))
    with pytest.raises(TransformError, match="unknown"):
        buf.lookup("world", "nowhere")
    buf.set_transform(np.eye(4), "map", "odom", 0)
    with pytest.raises(TransformError, match="not connected"):
        buf.lookup("world", "odom")


def test_tf_buffer_times_and_messages() -> None:
    from tf2_msgs.msg import TFMessage

    buf = TfBuffer(cache_s=1.0)
    buf.set_transform(_T([0, 0, 1]), "world", "camera_link", 0, static=True)
    for k in range(5):  # object moves 1 cm per 100 ms
        buf.set_transform(_T([0.01 * k, 0, 0]), "camera_link", "object_a", k * 100_000_000)
    assert buf.lookup("world", "object_a")[0, 3] == pytest.approx(0.04)  # latest
    assert buf.lookup("world", "object_a", 210_000_000)[0, 3] == pytest.approx(0.02)  # nearest
    with pytest.raises(TransformError, match="within 10 ms"):
        buf.lookup("world", "object_a", 250_000_000, tolerance_ns=10_000_000)
    assert not buf.can_transform("world", "object_a", 5_000_000_000)
    buf.set_transform(_T([1, 0, 0]), "camera_link", "object_a", 3_000_000_000)  # old ones leave the cache
    assert not buf.can_transform("world", "object_a", 0, tolerance_ns=1)

    msg = TFMessage(transforms=[cv.matrix_to_transform_stamped(_T([0, 0, 0.5]), "world", "panda_link0", 9)])
    bad = cv.matrix_to_transform_stamped(np.eye(4), "world", "bad", 9)
    bad.transform.rotation.w = 0.0
    msg.transforms.append(bad)
    with pytest.raises(TransformError, match="1 invalid"):
        buf.add_message(msg, static=True)
    assert buf.lookup("world", "panda_link0")[2, 3] == pytest.approx(0.5)  # the valid one was stored
