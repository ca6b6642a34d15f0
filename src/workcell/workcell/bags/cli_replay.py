"""Run a perception pipeline over a recorded bag, offline (no DDS), and write a new bag.

The new bag holds every original message plus the pipeline's outputs (instance mask,
detections, latents, markers, label info, object TF frames) stamped with the input
stamps. The same bag and --seed give byte-identical output messages.

    workcell replay bags/run1 --through depth_threshold -o bags/run1_perception
"""

from __future__ import annotations

import argparse

from workcell.bags.replay import ReplayConfig, replay
from workcell.constants import TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE, TOPIC_JOINT_STATES, TOPIC_RGBD_INFO
from workcell.errors import ConfigError


def _option(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    for cast in (int, float):
        try:
            return key, cast(value)
        except ValueError:
            pass
    return key, {"true": True, "false": False}.get(value.lower(), value)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from workcell.pipelines import PIPELINES

    parser.add_argument("bag", help="input rosbag2 directory (MCAP)")
    parser.add_argument("--through", required=True, metavar="PIPELINE",
                        help=f"pipeline to run: {', '.join(sorted(PIPELINES))}")
    parser.add_argument("-o", "--output", required=True, help="output bag directory")
    parser.add_argument("--seed", type=int, default=0, help="seed of numpy / random / torch")
    parser.add_argument("--option", type=_option, action="append", default=[], metavar="KEY=VALUE",
                        help="pipeline option (repeatable)")
    parser.add_argument("--color-topic", default=TOPIC_COLOR_IMAGE)
    parser.add_argument("--depth-topic", default=TOPIC_DEPTH_IMAGE)
    parser.add_argument("--info-topic", default=TOPIC_RGBD_INFO, help="camera_info (default: the aligned depth's, as the nodes read)")
    parser.add_argument("--namespace", default="", help="output namespace (default /perception, /apex for apex)")
    parser.add_argument("--max-frames", type=int, default=0, help="stop after N frames (0: all)")
    parser.add_argument("--joint-state-topic", default=TOPIC_JOINT_STATES,
                        help="the robot's joint states for the self-filter (a model whose preset has one)")
    parser.add_argument("--joint-state-tolerance", type=float, default=0.1, metavar="S",
                        help="largest stamp difference of a frame's joint states, seconds (the node's "
                             "joint_state_tolerance_s; default 0.1)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output bag")


def run(args: argparse.Namespace) -> int:
    from workcell.pipelines import PIPELINES

    if args.through not in PIPELINES:
        raise ConfigError(f"unknown pipeline {args.through!r}; known: {', '.join(sorted(PIPELINES))}")
    if not args.joint_state_tolerance >= 0:
        raise ConfigError(f"--joint-state-tolerance must be >= 0 seconds, got {args.joint_state_tolerance}")
    cfg = ReplayConfig(
        pipeline=args.through,
        output=args.output,
        seed=args.seed,
        pipeline_options=dict(args.option),
        color_topic=args.color_topic,
        depth_topic=args.depth_topic,
        info_topic=args.info_topic,
        namespace=args.namespace,
        max_frames=args.max_frames,
        joint_state_topic=args.joint_state_topic,
        joint_state_tolerance_ns=int(round(args.joint_state_tolerance * 1e9)),
        overwrite=args.overwrite,
    )
    report = replay(args.bag, cfg)
    print(report.summary())
    return 0
