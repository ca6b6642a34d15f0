"""Goal frames from files: image files on disk, or one frame of a recorded bag.

- image files: colour PNG (RGB), depth as a 16-bit PNG (``depth_scale`` metres per count,
  default millimetres as on the 16UC1 topics) or a ``.npy`` of float32 metres, and a camera
  JSON ``{"width", "height", "K": 3x3, "T_world_camera": 4x4}`` (optical frame -> world).
  `save_frame_files` writes that format (the demo saves its goal frame with it).
- bags: `frame_from_bag` takes the frame whose colour stamp is ``stamp_ns`` (0: the first
  complete frame) through the bag tools of `workcell.bags`.

Bad files raise workcell.errors.InputError / BagError naming the file and the cause.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from workcell.constants import DEPTH_UNIT_M
from workcell.errors import BagError, InputError
from workcell.records import CameraModel, RGBDFrame


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    try:
        with Image.open(path) as im:
            return np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{path}: not a readable image ({exc})") from None


def frame_from_files(color_path: str | Path, depth_path: str | Path, camera_path: str | Path,
                     depth_scale: float = 0.0, stamp_ns: int = 0) -> RGBDFrame:
    """An RGBDFrame from a colour PNG, a depth PNG/NPY and a camera JSON (see the module docstring)."""
    color_path, depth_path, camera_path = Path(color_path), Path(depth_path), Path(camera_path)
    rgb = _read_png(color_path)
    if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.dtype != np.uint8:
        raise InputError(f"{color_path}: expected an 8-bit RGB image, got shape {rgb.shape} {rgb.dtype}")
    rgb = np.ascontiguousarray(rgb[:, :, :3])
    if depth_path.suffix == ".npy":
        if not depth_path.is_file():
            raise InputError(f"{depth_path}: no such depth file")
        try:
            depth = np.load(depth_path).astype(np.float32)
        except (OSError, ValueError) as exc:
            raise InputError(f"{depth_path}: not a readable .npy ({exc})") from None
    else:
        raw = _read_png(depth_path)
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.int32, np.uint8):
            raise InputError(f"{depth_path}: expected a single-channel 16-bit depth PNG, got {raw.shape} {raw.dtype}")
        depth = raw.astype(np.float32) * float(depth_scale or DEPTH_UNIT_M)
    if depth.shape != rgb.shape[:2]:
        raise InputError(f"{depth_path}: depth {depth.shape} does not match colour {rgb.shape[:2]}")
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if not camera_path.is_file():
        raise InputError(f"{camera_path}: no such camera file")
    try:
        cam = json.loads(camera_path.read_text())
        K = np.asarray(cam["K"], float).reshape(3, 3)
        T = np.asarray(cam["T_world_camera"], float).reshape(4, 4)
        width, height = int(cam.get("width", rgb.shape[1])), int(cam.get("height", rgb.shape[0]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{camera_path}: camera JSON needs width, height, K (3x3) and T_world_camera (4x4): {exc}") from None
    if (height, width) != rgb.shape[:2]:
        raise InputError(f"{camera_path}: camera is {width}x{height} but the image is {rgb.shape[1]}x{rgb.shape[0]}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"{camera_path}: focal lengths must be positive")
    return RGBDFrame(rgb=rgb, depth=depth, camera=CameraModel(width=width, height=height, K=K),
                     T_world_camera=T, stamp_ns=int(stamp_ns))


def save_frame_files(frame: RGBDFrame, out_dir: str | Path, prefix: str = "goal") -> tuple[Path, Path, Path]:
    """Write a frame as <prefix>_color.png, <prefix>_depth.png (mm) and <prefix>_camera.json."""
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c, d, j = out / f"{prefix}_color.png", out / f"{prefix}_depth.png", out / f"{prefix}_camera.json"
    Image.fromarray(frame.rgb).save(c)
    mm = np.clip(np.round(frame.depth / DEPTH_UNIT_M), 0, 65535).astype(np.uint16)
    Image.fromarray(mm).save(d)
    T = frame.T_world_camera if frame.T_world_camera is not None else np.eye(4)
    j.write_text(json.dumps({"width": frame.camera.width, "height": frame.camera.height,
                             "K": np.asarray(frame.camera.K).tolist(), "T_world_camera": np.asarray(T).tolist(),
                             "stamp_ns": int(frame.stamp_ns)}, indent=1))
    return c, d, j


def frame_from_bag(bag_path: str | Path, stamp_ns: int = 0) -> RGBDFrame:
    """The RGB-D frame of a bag with colour stamp ``stamp_ns`` (0: the first complete one)."""
    try:
        from workcell.bags.frames import iter_rgbd_frames  # the bags engineer's frame pairing
    except ImportError as exc:
        raise BagError(f"reading frames from bags is not available in this build: {exc}") from None
    for frame in iter_rgbd_frames(bag_path):
        if stamp_ns == 0 or frame.stamp_ns == stamp_ns:
            return frame
    raise BagError(f"{bag_path}: no complete RGB-D frame" + (f" with stamp {stamp_ns} ns" if stamp_ns else ""))
