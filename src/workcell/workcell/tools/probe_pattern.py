"""The known content the probe nodes send: pure numpy, no rclpy.

Both the talker and the listener compute a frame from its stamp alone, so the listener can
check every received byte against what must have been sent:

- image: (H, W, 3) uint8 with r = (u + 71 (u // 256) + o) % 256,
  g = (v + 131 (v // 256) + 2 o) % 256, b = (u v + o) % 256, where o = (stamp in ms) % 256:
  no two rows and no two columns are equal and consecutive frames differ, so a shifted row,
  a truncated buffer or a frame mix-up shows;
- objects: ``n`` boxes whose poses, sizes, ids, class ids and scores follow from the stamp.
"""

from __future__ import annotations

import numpy as np

from workcell.geometry import quaternion_from_yaw
from workcell.records import ObjectEstimate, Pose, SceneEstimate


def stamp_offset(stamp_ns: int) -> int:
    return (int(stamp_ns) // 1_000_000) % 256


def probe_image(stamp_ns: int, width: int = 640, height: int = 480) -> np.ndarray:
    """(height, width, 3) uint8 test pattern of this stamp."""
    o = stamp_offset(stamp_ns)
    v, u = np.mgrid[0:height, 0:width].astype(np.int64)
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (u + 71 * (u // 256) + o) % 256
    img[..., 1] = (v + 131 * (v // 256) + 2 * o) % 256
    img[..., 2] = (u * v + o) % 256
    return img


def probe_scene(stamp_ns: int, n_objects: int = 3) -> SceneEstimate:
    """``n_objects`` boxes in ``world`` whose every field follows from the stamp."""
    o = stamp_offset(stamp_ns)
    objects = []
    for k in range(n_objects):
        yaw = 0.1 * (o + k)
        objects.append(
            ObjectEstimate(
                id=f"probe_{k}",
                mask_id=k + 1,
                score=round(0.5 + 0.1 * k + o / 1000.0, 6),
                class_id=f"class_{k}",
                pose=Pose(np.array([0.1 * k, 0.001 * o, 0.02 + 0.01 * k]), quaternion_from_yaw(yaw)),
                size=np.array([0.05 + 0.01 * k, 0.04, 0.03 + 0.001 * o]),
            )
        )
    return SceneEstimate(stamp_ns=int(stamp_ns), instance_mask=np.zeros((0, 0), np.uint16), objects=objects)
