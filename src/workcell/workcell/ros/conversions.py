"""ROS messages <-> the typed records of workcell.records.

Only message types are imported here, no node machinery, so the functions are plain
unit-testable code. Bad input raises workcell.errors.InputError (CameraInfoError for
intrinsics) with a message that names the field and the cause: a node catches it, logs it,
counts it on /diagnostics and keeps running.

Conventions (docs/ros-contract.md): stamps are int nanoseconds; poses are
position + quaternion x, y, z, w; ``T_a_b`` maps frame-b points to frame a; depth in records
is float32 metres with 0 = no return; instance masks are uint16, 0 = background.
"""

from __future__ import annotations

import array
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Quaternion, Transform, TransformStamped, Vector3
from geometry_msgs.msg import Pose as PoseMsg
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage
from vision_msgs.msg import (
    BoundingBox2D,
    BoundingBox3D,
    Detection2D,
    Detection2DArray,
    Detection3D,
    Detection3DArray,
    LabelInfo,
    ObjectHypothesis,
    ObjectHypothesisWithPose,
    VisionClass,
)
from visualization_msgs.msg import Marker, MarkerArray
from workcell_msgs.msg import ObjectLatents

from workcell.constants import DEPTH_UNIT_M, ENCODING_MASK, OBJECT_FRAME_PREFIX, PANDA_JOINTS
from workcell.errors import CameraInfoError, InputError
from workcell.geometry import matrix_to_quaternion, quaternion_to_matrix
from workcell.records import CameraModel, ObjectEstimate, Pose, RGBDFrame, RobotState, SceneEstimate

NS_PER_S = 1_000_000_000

# encoding -> (numpy dtype, channels). Multi-byte encodings are little endian
# (is_bigendian = 0), as every x86/ARM publisher sends them.
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgra8": (np.dtype(np.uint8), 4),
    "mono8": (np.dtype(np.uint8), 1),
    "8UC1": (np.dtype(np.uint8), 1),
    "8UC3": (np.dtype(np.uint8), 3),
    "mono16": (np.dtype("<u2"), 1),
    "16UC1": (np.dtype("<u2"), 1),
    "32FC1": (np.dtype("<f4"), 1),
    "32SC1": (np.dtype("<i4"), 1),
    "64FC1": (np.dtype("<f8"), 1),
}


# --- stamps -------------------------------------------------------------------------------


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> int nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """int nanoseconds (>= 0) -> builtin_interfaces/Time."""
    ns = int(ns)
    if ns < 0:
        raise InputError(f"stamp must be >= 0 ns, got {ns}")
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def make_header(frame_id: str, stamp_ns: int) -> Header:
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=str(frame_id))


# --- images -------------------------------------------------------------------------------


def image_to_numpy(msg: Image, expected_encodings: Iterable[str] | None = None) -> np.ndarray:
    """sensor_msgs/Image -> (H, W) or (H, W, C) array (a copy, native byte order).

    Validates the encoding (against ``expected_encodings`` when given), the size, ``step``
    and the data length; raises InputError naming the cause.
    """
    enc = msg.encoding
    if expected_encodings is not None:
        allowed = list(expected_encodings)
        if enc not in allowed:
            raise InputError(f"image encoding {enc!r} not accepted here (expected one of {allowed})")
    if enc not in ENCODINGS:
        raise InputError(f"unsupported image encoding {enc!r} (supported: {sorted(ENCODINGS)})")
    dtype, channels = ENCODINGS[enc]
    h, w = int(msg.height), int(msg.width)
    if h <= 0 or w <= 0:
        raise InputError(f"image has empty size {w}x{h}")
    row = w * channels * dtype.itemsize
    step = int(msg.step)
    if step < row:
        raise InputError(f"image step {step} is smaller than width*channels*bytes = {row} ({enc}, {w}x{h})")
    n = len(msg.data)
    if n != step * h:
        raise InputError(f"image data has {n} bytes, expected step*height = {step}*{h} = {step * h}")
    if dtype.itemsize > 1 and msg.is_bigendian:
        dtype = dtype.newbyteorder(">")
    try:
        buf = np.frombuffer(msg.data, dtype=np.uint8)
    except TypeError:  # a plain list of ints
        buf = np.asarray(msg.data, dtype=np.uint8)
    rows = buf.reshape(h, step)[:, :row]
    arr = np.ascontiguousarray(rows).view(dtype).reshape((h, w, channels) if channels > 1 else (h, w))
    return arr.astype(dtype.newbyteorder("="), copy=True)


def numpy_to_image(arr: np.ndarray, encoding: str, stamp_ns: int = 0, frame_id: str = "") -> Image:
    """(H, W) or (H, W, C) array -> sensor_msgs/Image (little endian, packed rows)."""
    if encoding not in ENCODINGS:
        raise InputError(f"unsupported image encoding {encoding!r} (supported: {sorted(ENCODINGS)})")
    dtype, channels = ENCODINGS[encoding]
    a = np.asarray(arr)
    if a.ndim == 3 and a.shape[2] == 1 and channels == 1:
        a = a[:, :, 0]
    expected_ndim = 3 if channels > 1 else 2
    if a.ndim != expected_ndim or (channels > 1 and a.shape[2] != channels):
        raise InputError(f"array of shape {a.shape} does not fit encoding {encoding!r} ({channels} channel(s))")
    if a.dtype != dtype.newbyteorder("="):
        if a.dtype.kind != dtype.kind and not (a.dtype.kind in "iub" and dtype.kind in "iu"):
            raise InputError(f"array dtype {a.dtype} does not fit encoding {encoding!r} ({dtype})")
        if a.dtype.kind in "iu" and a.size and (a.min() < np.iinfo(dtype).min or a.max() > np.iinfo(dtype).max):
            raise InputError(f"array values outside the range of {dtype} for encoding {encoding!r}")
    a = np.ascontiguousarray(a, dtype=dtype)
    h, w = a.shape[:2]
    msg = Image()
    msg.header = make_header(frame_id, stamp_ns)
    msg.height, msg.width = int(h), int(w)
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(w * channels * dtype.itemsize)
    # array.array: assigning bytes is checked value by value under ROS_PYTHON_CHECK_FIELDS (50 ms per frame)
    msg.data = array.array("B", a.tobytes())
    return msg


def depth_image_to_meters(msg: Image) -> np.ndarray:
    """Depth image -> (H, W) float32 metres, 0 = no return.

    16UC1 is millimetres (realsense-ros), 32FC1 is metres; NaN, inf and negative values
    become 0.
    """
    arr = image_to_numpy(msg, expected_encodings=("16UC1", "32FC1"))
    if msg.encoding == "16UC1":
        return (arr.astype(np.float32) * np.float32(DEPTH_UNIT_M)).astype(np.float32)
    depth = arr.astype(np.float32)
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def meters_to_depth_image(depth: np.ndarray, stamp_ns: int, frame_id: str, encoding: str = "16UC1") -> Image:
    """(H, W) float metres -> 16UC1 millimetres (rounded, clipped, 0 = no return) or 32FC1."""
    d = np.asarray(depth, dtype=np.float32)
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    if encoding == "16UC1":
        mm = np.rint(d / DEPTH_UNIT_M)
        mm[mm > np.iinfo(np.uint16).max] = 0  # beyond the 16-bit range: no return
        mm = mm.astype(np.uint16)
        return numpy_to_image(mm, "16UC1", stamp_ns, frame_id)
    if encoding == "32FC1":
        return numpy_to_image(d.astype(np.float32), "32FC1", stamp_ns, frame_id)
    raise InputError(f"depth encoding must be 16UC1 or 32FC1, got {encoding!r}")


def mask_to_image(mask: np.ndarray, stamp_ns: int, frame_id: str) -> Image:
    """(H, W) integer label image -> 16UC1 sensor_msgs/Image (0 = background)."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputError(f"instance mask must be (H, W), got shape {m.shape}")
    return numpy_to_image(m, ENCODING_MASK, stamp_ns, frame_id)


def image_to_mask(msg: Image) -> np.ndarray:
    """16UC1 label image -> (H, W) uint16."""
    return image_to_numpy(msg, expected_encodings=(ENCODING_MASK,)).astype(np.uint16)


# --- camera info --------------------------------------------------------------------------


def camera_info_to_model(msg: CameraInfo) -> CameraModel:
    """sensor_msgs/CameraInfo -> CameraModel; CameraInfoError on missing/zero K or size."""
    if len(msg.k) != 9:
        raise CameraInfoError(f"camera_info K has {len(msg.k)} entries, expected 9")
    K = np.asarray(msg.k, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(K)):
        raise CameraInfoError("camera_info K has non-finite entries")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CameraInfoError(f"camera_info K is missing or zero (fx={K[0, 0]}, fy={K[1, 1]})")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise CameraInfoError(f"camera_info has empty size {msg.width}x{msg.height}")
    D = np.asarray(msg.d, dtype=float)
    if D.size == 0:
        D = np.zeros(5)
    return CameraModel(width=int(msg.width), height=int(msg.height), K=K, D=D, frame_id=msg.header.frame_id or
                       CameraModel.__dataclass_fields__["frame_id"].default)


def camera_model_to_info(cam: CameraModel, stamp_ns: int) -> CameraInfo:
    """CameraModel -> sensor_msgs/CameraInfo (plumb_bob, R = I, P = [K | 0])."""
    msg = CameraInfo()
    msg.header = make_header(cam.frame_id, stamp_ns)
    msg.width, msg.height = int(cam.width), int(cam.height)
    msg.distortion_model = "plumb_bob"
    D = np.zeros(5)
    d = np.asarray(cam.D, dtype=float).ravel()
    D[: min(5, d.size)] = d[:5]
    msg.d = [float(x) for x in D]
    K = np.asarray(cam.K, dtype=float)
    msg.k = [float(x) for x in K.ravel()]
    msg.r = [float(x) for x in np.eye(3).ravel()]
    P = np.zeros((3, 4))
    P[:, :3] = K
    msg.p = [float(x) for x in P.ravel()]
    return msg


def rgbd_from_msgs(
    color: Image,
    depth: Image,
    info: CameraInfo,
    T_world_camera: np.ndarray | None = None,
    max_stamp_skew_ns: int = 0,
) -> RGBDFrame:
    """Colour + aligned depth + camera info -> RGBDFrame (rgb8 colour; bgr8 is converted).

    Rejects (InputError) colour/depth/info of different sizes and colour/depth stamps that
    differ by more than ``max_stamp_skew_ns`` (0: must be equal, as the contract says).
    """
    rgb = image_to_numpy(color, expected_encodings=("rgb8", "bgr8"))
    if color.encoding == "bgr8":
        rgb = np.ascontiguousarray(rgb[:, :, ::-1])
    d = depth_image_to_meters(depth)
    cam = camera_info_to_model(info)
    if rgb.shape[:2] != d.shape:
        raise InputError(f"colour is {rgb.shape[1]}x{rgb.shape[0]} but depth is {d.shape[1]}x{d.shape[0]}")
    if (cam.height, cam.width) != d.shape:
        raise InputError(f"camera_info is {cam.width}x{cam.height} but images are {d.shape[1]}x{d.shape[0]}")
    t_color, t_depth = stamp_to_ns(color.header.stamp), stamp_to_ns(depth.header.stamp)
    if abs(t_color - t_depth) > max_stamp_skew_ns:
        raise InputError(f"colour stamp {t_color} and depth stamp {t_depth} differ by {abs(t_color - t_depth)} ns")
    T = None if T_world_camera is None else np.asarray(T_world_camera, dtype=float)
    if T is not None and T.shape != (4, 4):
        raise InputError(f"T_world_camera must be 4x4, got {T.shape}")
    return RGBDFrame(rgb=rgb, depth=d, camera=cam, T_world_camera=T, stamp_ns=t_color)


# --- poses and transforms -----------------------------------------------------------------


def pose_to_msg(pose: Pose) -> PoseMsg:
    p = np.asarray(pose.position, dtype=float)
    q = np.asarray(pose.quaternion, dtype=float)
    return PoseMsg(
        position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def msg_to_pose(msg: PoseMsg) -> Pose:
    """geometry_msgs/Pose -> Pose (quaternion normalised; InputError on a zero quaternion)."""
    q = np.array([msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w], dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise InputError(f"pose has a zero or non-finite quaternion {q.tolist()}")
    return Pose(np.array([msg.position.x, msg.position.y, msg.position.z], dtype=float), q / n)


def matrix_to_transform(T: np.ndarray) -> Transform:
    T = np.asarray(T, dtype=float)
    q = matrix_to_quaternion(T[:3, :3])
    return Transform(
        translation=Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def transform_to_matrix(tf: Transform) -> np.ndarray:
    """geometry_msgs/Transform -> 4x4 (quaternion normalised)."""
    q = np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w], dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise InputError(f"transform has a zero or non-finite quaternion {q.tolist()}")
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(q / n)
    T[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
    return T


def matrix_to_transform_stamped(T: np.ndarray, parent_frame: str, child_frame: str, stamp_ns: int) -> TransformStamped:
    """T_parent_child (4x4) -> TransformStamped (header.frame_id = parent, child_frame_id = child)."""
    return TransformStamped(
        header=make_header(parent_frame, stamp_ns), child_frame_id=str(child_frame), transform=matrix_to_transform(T)
    )


def transform_stamped_to_matrix(msg: TransformStamped) -> np.ndarray:
    """TransformStamped -> T_parent_child (4x4)."""
    return transform_to_matrix(msg.transform)


# --- joint states -------------------------------------------------------------------------


def joint_state_to_robot_state(
    msg: JointState,
    T_world_base: np.ndarray,
    stamp_ns: int | None = None,
    tolerance_ns: int = 0,
    joint_names: Sequence[str] = PANDA_JOINTS,
) -> RobotState | None:
    """sensor_msgs/JointState + the base's pose (panda_link0 in world, (4, 4)) -> RobotState, the positions in
    ``joint_names`` order (RobotState's: panda_joint1..7, panda_finger_joint1..2; the message may list its joints
    in any order and more of them).

    None where the message does not give the robot's state at ``stamp_ns``: a joint of ``joint_names`` missing or
    without a finite position, or a stamp more than ``tolerance_ns`` away (not checked when ``stamp_ns`` is None).
    """
    if stamp_ns is not None and abs(stamp_to_ns(msg.header.stamp) - int(stamp_ns)) > tolerance_ns:
        return None
    return joint_states_to_robot_state([msg], T_world_base, joint_names)


def joint_states_to_robot_state(
    msgs: Sequence[JointState], T_world_base: np.ndarray, joint_names: Sequence[str] = PANDA_JOINTS
) -> RobotState | None:
    """Several sensor_msgs/JointState (a driver that publishes the arm and the gripper apart), first the one to
    prefer, + the base's pose -> RobotState: each joint of ``joint_names`` from the first message that lists it
    with a finite position (a message whose positions do not match its names is skipped); None where a joint is
    in none of them."""
    q = np.full(len(joint_names), np.nan)
    want = {n: i for i, n in enumerate(joint_names)}
    for msg in msgs:
        names, positions = list(msg.name), list(msg.position)
        if len(positions) != len(names):
            continue
        for n, p in zip(names, positions):
            i = want.get(n)
            if i is not None and not np.isfinite(q[i]) and np.isfinite(p):
                q[i] = float(p)
        if np.all(np.isfinite(q)):
            break
    T = np.asarray(T_world_base, dtype=float)
    if not np.all(np.isfinite(q)) or T.shape != (4, 4):
        return None
    return RobotState(joint_positions=q, T_world_base=T.copy())


# --- detections ---------------------------------------------------------------------------


def _hypothesis(obj: ObjectEstimate, pose: Pose | None) -> ObjectHypothesisWithPose:
    h = ObjectHypothesisWithPose()
    h.hypothesis = ObjectHypothesis(class_id=str(obj.class_id), score=float(obj.score))
    if pose is not None:
        h.pose.pose = pose_to_msg(pose)
    return h


def scene_to_detection3d_array(scene: SceneEstimate, frame_id: str, stamp_ns: int | None = None) -> Detection3DArray:
    """Objects with a box -> vision_msgs/Detection3DArray (bbox = min-volume box, id = object id).

    Objects without a pose/size (e.g. 2D-only tracks) are left out.
    """
    stamp = scene.stamp_ns if stamp_ns is None else stamp_ns
    header = make_header(frame_id, stamp)
    out = Detection3DArray(header=header)
    for obj in scene.objects:
        if obj.pose is None or obj.size is None:
            continue
        det = Detection3D(header=header, id=str(obj.id))
        size = np.asarray(obj.size, dtype=float)
        det.bbox = BoundingBox3D(center=pose_to_msg(obj.pose), size=Vector3(x=float(size[0]), y=float(size[1]),
                                                                            z=float(size[2])))
        det.results = [_hypothesis(obj, obj.pose)]
        out.detections.append(det)
    return out


def detection3d_array_to_objects(msg: Detection3DArray) -> list[ObjectEstimate]:
    """vision_msgs/Detection3DArray -> ObjectEstimates (best hypothesis per detection).

    mask_id = the numeric id (the perception contract: mask value = detection id), else the
    position + 1 (e.g. ground-truth objects, whose ids are names).
    """
    objects = []
    for i, det in enumerate(msg.detections):
        class_id, score = "", 1.0
        if det.results:
            best = max(det.results, key=lambda r: r.hypothesis.score)
            class_id, score = best.hypothesis.class_id, float(best.hypothesis.score)
        s = det.bbox.size
        objects.append(
            ObjectEstimate(
                id=det.id,
                mask_id=int(det.id) if det.id.isdigit() and int(det.id) <= 65535 else i + 1,
                score=score,
                pose=msg_to_pose(det.bbox.center),
                size=np.array([s.x, s.y, s.z], dtype=float),
                class_id=class_id,
            )
        )
    return objects


def scene_to_detection2d_array(scene: SceneEstimate, frame_id: str, stamp_ns: int | None = None) -> Detection2DArray:
    """Objects with a 2D box (cx, cy, w, h pixels) -> vision_msgs/Detection2DArray (id = track id).

    Objects without ``bbox2d`` get the tight box of their mask pixels; objects with neither
    are left out.
    """
    stamp = scene.stamp_ns if stamp_ns is None else stamp_ns
    header = make_header(frame_id, stamp)
    out = Detection2DArray(header=header)
    for obj in scene.objects:
        box = obj.bbox2d if obj.bbox2d is not None else mask_bbox(scene.instance_mask, obj.mask_id)
        if box is None:
            continue
        cx, cy, w, h = (float(v) for v in box)
        det = Detection2D(header=header, id=str(obj.id))
        det.bbox = BoundingBox2D(size_x=w, size_y=h)
        det.bbox.center.position.x, det.bbox.center.position.y = cx, cy
        det.results = [_hypothesis(obj, obj.pose)]
        out.detections.append(det)
    return out


def mask_bbox(mask: np.ndarray, label: int) -> tuple[float, float, float, float] | None:
    """Tight (cx, cy, w, h) pixel box of ``mask == label``, None when the label is absent."""
    if mask is None or np.size(mask) == 0:
        return None
    vs, us = np.nonzero(np.asarray(mask) == label)
    if us.size == 0:
        return None
    u0, u1, v0, v1 = float(us.min()), float(us.max()) + 1.0, float(vs.min()), float(vs.max()) + 1.0
    return ((u0 + u1) / 2.0, (v0 + v1) / 2.0, u1 - u0, v1 - v0)


# --- latents ------------------------------------------------------------------------------


def scene_to_latents(scene: SceneEstimate, stamp_ns: int | None = None, frame_id: str = "") -> ObjectLatents:
    """Objects with a latent -> workcell_msgs/ObjectLatents (row-major [len(ids), dim]).

    All latents must have the same length (InputError otherwise).
    """
    stamp = scene.stamp_ns if stamp_ns is None else stamp_ns
    rows = [(o.id, np.asarray(o.latent, dtype=np.float32).ravel()) for o in scene.objects if o.latent is not None]
    dims = {r.size for _, r in rows}
    if len(dims) > 1:
        raise InputError(f"latents of different lengths {sorted(dims)} cannot share one message")
    dim = dims.pop() if dims else 0
    msg = ObjectLatents(header=make_header(frame_id, stamp))
    msg.ids = [str(i) for i, _ in rows]
    msg.dim = int(dim)
    data = np.concatenate([r for _, r in rows]) if rows else np.zeros(0, np.float32)
    msg.data = array.array("f", data.astype(np.float32).tobytes())
    return msg


def latents_to_dict(msg: ObjectLatents) -> dict[str, np.ndarray]:
    """workcell_msgs/ObjectLatents -> {id: (dim,) float32}; InputError if data length mismatches."""
    n, dim = len(msg.ids), int(msg.dim)
    data = np.asarray(msg.data, dtype=np.float32)
    if data.size != n * dim:
        raise InputError(f"latents data has {data.size} values, expected len(ids)*dim = {n}*{dim}")
    mat = data.reshape(n, dim) if n else np.zeros((0, dim), np.float32)
    return {str(i): mat[k].copy() for k, i in enumerate(msg.ids)}


# --- visualisation, TF, labels ------------------------------------------------------------


def _id_color(key: str) -> ColorRGBA:
    """A stable colour per object id (hash -> hue)."""
    import colorsys
    import zlib

    hue = (zlib.crc32(key.encode()) % 360) / 360.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.8, 0.95)
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=0.5)


def scene_to_markers(scene: SceneEstimate, frame_id: str, stamp_ns: int | None = None, ns: str = "objects",
                     lifetime_s: float = 0.0) -> MarkerArray:
    """Boxes + id labels for RViz/Foxglove; starts with a DELETEALL so vanished objects go away."""
    stamp = scene.stamp_ns if stamp_ns is None else stamp_ns
    header = make_header(frame_id, stamp)
    out = MarkerArray()
    out.markers.append(Marker(header=header, ns=ns, id=0, action=Marker.DELETEALL))
    life_sec = int(lifetime_s)
    life_ns = int(round((lifetime_s - life_sec) * NS_PER_S))
    k = 0
    for obj in scene.objects:
        if obj.pose is None or obj.size is None:
            continue
        size = np.asarray(obj.size, dtype=float)
        box = Marker(header=header, ns=ns, id=2 * k + 1, type=Marker.CUBE, action=Marker.ADD)
        box.pose = pose_to_msg(obj.pose)
        box.scale = Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2]))
        box.color = _id_color(str(obj.id))
        box.lifetime.sec, box.lifetime.nanosec = life_sec, life_ns
        text = Marker(header=header, ns=ns, id=2 * k + 2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
        text.pose = pose_to_msg(obj.pose)
        text.pose.position.z += float(size[2]) / 2.0 + 0.02
        text.scale.z = 0.03
        text.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        text.text = str(obj.id)
        text.lifetime.sec, text.lifetime.nanosec = life_sec, life_ns
        out.markers += [box, text]
        k += 1
    return out


def object_frame(object_id: str) -> str:
    """TF frame of an object: ``object_<id>``."""
    return f"{OBJECT_FRAME_PREFIX}{object_id}"


def scene_to_tf(scene: SceneEstimate, parent_frame: str, stamp_ns: int | None = None) -> TFMessage:
    """One TransformStamped per object with a pose: parent_frame -> ``object_<id>``."""
    stamp = scene.stamp_ns if stamp_ns is None else stamp_ns
    out = TFMessage()
    for obj in scene.objects:
        if obj.pose is None:
            continue
        out.transforms.append(matrix_to_transform_stamped(obj.pose.matrix(), parent_frame, object_frame(obj.id),
                                                          stamp))
    return out


def label_info(ids: Mapping[int, str] | Sequence[tuple[int, str]] | Sequence[int] | Sequence[str], stamp_ns: int = 0,
               frame_id: str = "", threshold: float = 0.0) -> LabelInfo:
    """vision_msgs/LabelInfo: the class map of a label image.

    ``ids``: {label: name}, [(label, name), ...], [label, ...] (names ``object_<label>``),
    or [name, ...] (labels 1..n in order). Label 0 (background) is added as "background"
    unless given. Labels must fit uint16 (65535 means "unlabeled" by the upstream comment).
    """
    if isinstance(ids, Mapping):
        pairs = list(ids.items())
    else:
        items = list(ids)
        if all(isinstance(x, (int, np.integer)) for x in items):
            pairs = [(int(x), object_frame(str(int(x)))) for x in items]
        elif all(isinstance(x, str) for x in items):
            pairs = [(i + 1, x) for i, x in enumerate(items)]
        else:
            pairs = list(items)
    mapping: dict[int, str] = {}
    for pair in pairs:
        try:
            k, v = pair
            mapping[int(k)] = str(v)
        except (TypeError, ValueError):
            raise InputError(f"label entry {pair!r} is not (label, name)") from None
    mapping.setdefault(0, "background")
    msg = LabelInfo(header=make_header(frame_id, stamp_ns), threshold=float(threshold))
    for k in sorted(mapping):
        if not 0 <= k <= 65535:
            raise InputError(f"label {k} does not fit VisionClass.class_id (uint16)")
        msg.class_map.append(VisionClass(class_id=k, class_name=mapping[k]))
    return msg
