"""The ROS contract of the workcell, in one place.

Topic names, frame ids, label conventions and default QoS depths, as specified in
docs/ros-contract.md. Changing a name here is a breaking
change: change the docs and the tests together with it. Pure Python: no rclpy import.
"""

from __future__ import annotations

# --- Frames (REP 103/105; optical frames X right, Y down, Z forward) ----------------
FRAME_WORLD = "world"
FRAME_ROBOT_BASE = "panda_link0"
FRAME_CAMERA_LINK = "camera_link"
FRAME_CAMERA_OPTICAL = "camera_color_optical_frame"
OBJECT_FRAME_PREFIX = "object_"  # per-object TF frames: object_<id>

# --- Camera topics (realsense-ros names) ---------------------------------------------
TOPIC_COLOR_IMAGE = "/camera/camera/color/image_raw"
TOPIC_COLOR_INFO = "/camera/camera/color/camera_info"
TOPIC_DEPTH_IMAGE = "/camera/camera/aligned_depth_to_color/image_raw"
TOPIC_DEPTH_INFO = "/camera/camera/aligned_depth_to_color/camera_info"
# The camera_info every RGB-D consumer reads by default (the dreamup3d_perception node, the planner, `workcell
# replay`, frames from bags): the aligned depth's, whose intrinsics are the colour image's. realsense-ros publishes
# it with the aligned stream (align_depth.enable:=true), the simulator always. Colour-only consumers (the APEX
# node) read TOPIC_COLOR_INFO, which a colour stream always has.
TOPIC_RGBD_INFO = TOPIC_DEPTH_INFO
TOPIC_JOINT_STATES = "/joint_states"
# the joints of RobotState.joint_positions, in its order (a /joint_states message may list them in any order)
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_finger_joint1", "panda_finger_joint2")

# --- TF -------------------------------------------------------------------------------
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"

# --- Simulation ground truth (published only by the simulator) -------------------------
TOPIC_GT_INSTANCE_MASK = "/sim/ground_truth/instance_mask"
TOPIC_GT_OBJECTS = "/sim/ground_truth/objects"

# --- Perception -----------------------------------------------------------------------
NS_PERCEPTION = "/perception"
NS_APEX = "/apex"
TOPIC_PERCEPTION_OBJECTS = "/perception/objects"
TOPIC_APEX_DETECTIONS = "/apex/detections"
REL_INSTANCE_MASK = "instance_mask"  # <ns>/instance_mask
REL_LABEL_INFO = "label_info"  # <ns>/label_info
REL_LATENTS = "latents"  # <ns>/latents
REL_MARKERS = "markers"  # <ns>/markers
TOPIC_DIAGNOSTICS = "/diagnostics"
TOPIC_CLOCK = "/clock"


def ns_topic(ns: str, rel: str) -> str:
    """Join a namespace and a relative topic name: ns_topic('/perception', 'latents')."""
    return ns.rstrip("/") + "/" + rel


# --- Planning and control -----------------------------------------------------------
ACTION_PICK_PLACE = "/sim_bridge/pick_place"
SERVICE_RESET_SCENE = "/sim_bridge/reset_scene"
SERVICE_SET_GOAL = "/rearrange_planner/set_goal"
ACTION_REARRANGE = "/rearrange_planner/rearrange"

# --- Image encodings ------------------------------------------------------------------
ENCODING_COLOR = "rgb8"
ENCODING_DEPTH = "16UC1"  # millimetres, 0 = no return
ENCODING_MASK = "16UC1"  # label image, 0 = background
DEPTH_UNIT_M = 0.001  # one count of a 16UC1 depth image, in metres

# --- Labels ---------------------------------------------------------------------------
# Instance mask labels on the topics: 0 = background (table, walls, robot); objects 1..n.
LABEL_BACKGROUND = 0

# --- QoS depths -----------------------------------------------------------------------
SENSOR_QOS_DEPTH = 5  # qos_profile_sensor_data: best effort, keep last 5
LATCHED_QOS_DEPTH = 1  # /tf_static, label_info: reliable + transient local

# --- Environment ------------------------------------------------------------------------
ENV_DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DEFAULT_DISCOVERY_RANGE = "LOCALHOST"
