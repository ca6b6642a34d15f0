"""The simulated RealSense-like RGB-D camera: intrinsics presets, pose, and the OpenGL
matrices pybullet renders with.

Frames: ``camera_link`` is x forward, y left, z up (realsense-ros); the colour optical
frame (``camera_color_optical_frame``) is X right, Y down, Z forward, at the same origin
(the simulated colour and depth share one viewpoint: depth is aligned to colour by
construction). ``T_world_camera`` in records is always the optical frame -> world.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from workcell.constants import FRAME_CAMERA_OPTICAL
from workcell.errors import ConfigError
from workcell.records import CameraModel

# optical axes expressed in camera_link: X_opt = -y_link, Y_opt = -z_link, Z_opt = x_link
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

# Nominal colour-stream intrinsics at 640x480 (fx, fy, cx, cy). Real units vary by a few
# pixels per device; these are typical factory calibrations of the colour sensor.
INTRINSICS_640x480: dict[str, tuple[float, float, float, float]] = {
    "d435": (615.0, 615.0, 319.5, 239.5),
    "d415": (607.0, 607.0, 319.5, 239.5),
}

# named resolutions: the realsense colour modes we simulate (4:3 640x480 and 320x240, 16:9 424x240)
RESOLUTIONS: dict[str, tuple[int, int]] = {"640x480": (640, 480), "424x240": (424, 240), "320x240": (320, 240)}


def scaled_intrinsics(model: str, width: int, height: int) -> tuple[float, float, float, float]:
    """Intrinsics of ``model`` at any image size, from its 1920x1080 colour sensor.

    The 640x480 mode is a 1440x1080 centre crop of the sensor scaled by 640/1440 (this is
    how the realsense colour modes relate). An image of WxH takes the largest centred crop
    of the sensor with aspect W/H and scales it to W: 424x240 (16:9) sees the full width,
    128x128 a 1080x1080 square. Pixels stay square; the principal point is the centre.
    """
    if model not in INTRINSICS_640x480:
        raise ConfigError(f"unknown camera model {model!r}; known: {', '.join(INTRINSICS_640x480)}")
    if width <= 0 or height <= 0:
        raise ConfigError(f"camera size must be positive, got {width}x{height}")
    fx, fy, _, _ = INTRINSICS_640x480[model]
    fx_sensor, fy_sensor = fx * 1440.0 / 640.0, fy * 1440.0 / 640.0  # at 1920x1080
    crop_w = min(1920.0, 1080.0 * width / height)
    s = width / crop_w
    return fx_sensor * s, fy_sensor * s, (width - 1) / 2.0, (height - 1) / 2.0


def look_at_matrix(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_optical of a camera at ``eye`` looking at ``target`` (optical Z forward,
    X right, Y down, image 'up' towards ``up``)."""
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise ConfigError("look_at: eye and target coincide")
    z /= n
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight along up: pick any right vector
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass
class CameraConfig:
    """A RealSense-like RGB-D camera.

    width/height: image size; fx, fy, cx, cy: intrinsics in pixels (see the presets).
    mount: "stand" (fixed, pose ``T_world_camera``) or "hand" (pose ``T_hand_camera``
    relative to the Panda hand link). T_*: optical frame -> parent, 4x4.
    near/far: render clip planes (m); depth_min/depth_max: the sensor's valid range (m);
    beyond it there is no return (0). model: "d435" | "d415" (for info only once built).
    render_scale: render at this fraction of the size and upsample (nearest) to width x
    height: faster, at the cost of detail (pixel blocks of 1/render_scale, depth edges
    blocky, up to half an output pixel of lateral error). 1.0 = full resolution.
    """

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    model: str = "d435"
    mount: str = "stand"
    T_world_camera: np.ndarray = field(default_factory=lambda: look_at_matrix((0.85, 0.0, 0.65), (0.0, 0.0, 0.0)))
    T_hand_camera: np.ndarray = field(
        default_factory=lambda: look_at_matrix((0.05, 0.0, 0.02), (0.05, 0.0, 0.5), up=(1.0, 0.0, 0.0))
    )
    near: float = 0.05
    far: float = 6.0
    depth_min: float = 0.2
    depth_max: float = 4.0
    render_scale: float = 1.0

    # --- presets ------------------------------------------------------------------------
    @staticmethod
    def d435(width: int = 640, height: int = 480, **kw) -> CameraConfig:
        fx, fy, cx, cy = scaled_intrinsics("d435", width, height)
        return CameraConfig(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, model="d435", **kw)

    @staticmethod
    def d415(width: int = 640, height: int = 480, **kw) -> CameraConfig:
        fx, fy, cx, cy = scaled_intrinsics("d415", width, height)
        return CameraConfig(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, model="d415", **kw)

    @staticmethod
    def preset(model: str, resolution: str, **kw) -> CameraConfig:
        """``preset("d435", "424x240")``; resolution may also be any "WxH"."""
        w, h = parse_resolution(resolution)
        fx, fy, cx, cy = scaled_intrinsics(model, w, h)
        return CameraConfig(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy, model=model, **kw)

    def look_at(self, eye, target, up=(0.0, 0.0, 1.0)) -> CameraConfig:
        """A copy on a stand at ``eye`` looking at ``target`` (world coordinates)."""
        return replace(self, mount="stand", T_world_camera=look_at_matrix(eye, target, up))

    def on_hand(self, T_hand_camera: np.ndarray | None = None) -> CameraConfig:
        """A copy mounted on the Panda hand."""
        return replace(self, mount="hand", T_hand_camera=self.T_hand_camera if T_hand_camera is None else T_hand_camera)

    def resized(self, width: int, height: int) -> CameraConfig:
        """Same camera and field of view at another image size (intrinsics scaled)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    # --- derived ------------------------------------------------------------------------
    def validate(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width > 4096 or self.height > 4096:
            raise ConfigError(f"camera size {self.width}x{self.height} out of range")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError("camera focal lengths must be positive")
        if self.mount not in ("stand", "hand"):
            raise ConfigError(f"camera mount must be 'stand' or 'hand', got {self.mount!r}")
        if not 0 < self.near < self.far:
            raise ConfigError("camera clip planes must satisfy 0 < near < far")
        if not 0.1 <= self.render_scale <= 1.0:
            raise ConfigError(f"camera render_scale must be in [0.1, 1], got {self.render_scale}")

    def model_record(self) -> CameraModel:
        K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
        return CameraModel(self.width, self.height, K, np.zeros(5), FRAME_CAMERA_OPTICAL)

    def projection_gl(self) -> list[float]:
        """Column-major OpenGL projection whose pixel centres match K (pixel (u, v) sees
        the ray ((u - cx) / fx, (v - cy) / fy, 1) in the optical frame)."""
        W, H, n, f = self.width, self.height, self.near, self.far
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * self.fx / W
        P[0, 2] = (W - 1.0 - 2.0 * self.cx) / W
        P[1, 1] = 2.0 * self.fy / H
        P[1, 2] = (2.0 * self.cy + 1.0 - H) / H
        P[2, 2] = -(f + n) / (f - n)
        P[2, 3] = -2.0 * f * n / (f - n)
        P[3, 2] = -1.0
        return P.T.reshape(-1).tolist()

    def depth_from_buffer(self, zbuf: np.ndarray) -> np.ndarray:
        """OpenGL depth buffer [0, 1] -> optical-frame Z (metres), float32; far plane -> 0."""
        n, f = self.near, self.far
        # f * n / (f - (f - n) * zbuf) in float64, with the temporaries reused
        t = zbuf.astype(np.float64)
        t *= -(f - n)
        t += f
        np.divide(f * n, t, out=t)
        z = t.astype(np.float32)
        z[zbuf >= 1.0 - 1e-7] = 0.0
        return z


def view_gl(T_world_camera: np.ndarray) -> list[float]:
    """Column-major OpenGL view matrix (world -> GL camera, which is optical with Y, Z flipped)."""
    T_world_gl = T_world_camera @ np.diag([1.0, -1.0, -1.0, 1.0])
    return np.linalg.inv(T_world_gl).T.reshape(-1).tolist()


def parse_resolution(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480); named presets or any WxH."""
    if text in RESOLUTIONS:
        return RESOLUTIONS[text]
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise ConfigError(f"resolution must be WIDTHxHEIGHT (e.g. 640x480), got {text!r}") from exc
    if w <= 0 or h <= 0:
        raise ConfigError(f"resolution must be positive, got {text!r}")
    return w, h
