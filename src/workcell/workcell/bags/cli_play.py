"""Publish a recorded bag with its original timing and the QoS its publishers offered.

    workcell play bags/run1                     # real time
    workcell play bags/run1 --rate 0            # as fast as subscribers take them
    workcell play bags/run1 --loop --clock --topics /camera/camera/color/image_raw
"""

from __future__ import annotations

import argparse

from workcell.bags.player_node import PlayerConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory (MCAP) or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (0: as fast as subscribers take them)")
    parser.add_argument("--loop", action="store_true", help="play again and again")
    parser.add_argument("--topics", nargs="+", default=[], help="only these topics")
    parser.add_argument("--start", type=float, default=0.0, help="skip the first S seconds of the bag")
    parser.add_argument("--clock", action="store_true", help="publish /clock with the bag time")
    parser.add_argument("--clock-hz", type=float, default=100.0, help="/clock rate between messages")
    parser.add_argument("--qos-override", default="", metavar="FILE",
                        help="YAML of topic: {reliability, durability, history, depth} overrides")
    parser.add_argument("--delay", type=float, default=0.5, help="seconds to wait for discovery before playing")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="first wait up to S seconds until every topic has a subscriber (then --delay)")


def run(args: argparse.Namespace) -> int:
    from workcell.bags.player_node import run_player
    from workcell.bags.reader import BagReader

    cfg = PlayerConfig(
        bag=args.bag,
        rate=args.rate,
        loop=args.loop,
        topics=list(args.topics),
        start_s=args.start,
        clock=args.clock,
        clock_hz=args.clock_hz,
        qos_override_file=args.qos_override,
        delay_s=args.delay,
        wait_for_subscribers_s=args.wait_for_subscribers,
    )
    cfg.validate()
    with BagReader(args.bag) as bag:  # bad input fails here, before any ROS start-up
        if args.topics:
            bag.check_topics(args.topics)
    run_player(cfg)
    return 0
