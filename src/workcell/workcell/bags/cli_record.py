"""Record topics to a rosbag2 directory (MCAP storage + metadata.yaml).

Subscribes with the QoS the publishers offer (reliable only where offered, transient local
for /tf_static), writes the serialised messages as received, and closes the bag cleanly on
Ctrl-C / SIGTERM (or after --duration). A bag whose recorder was killed is rebuilt with
`workcell bag recover DIR`; at most the last --flush-interval seconds are lost. On a full
disk, or with --max-bytes, the recorder stops by itself: the bag ends at its last closed chunk
(readable as it is), the reason is printed in one line and the exit code is 1.

    workcell record -o bags/run1 --all --exclude '^/rosout'
    workcell record -o bags/cam /camera/camera/color/image_raw /tf_static --zstd
"""

from __future__ import annotations

import argparse

from workcell.bags.recorder_node import RecorderConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = RecorderConfig()
    parser.add_argument("topics", nargs="*", help="topics to record (recorded once they appear)")
    parser.add_argument("-o", "--output", default="", help="bag directory to create (default bags/session_<UTC>)")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic, also ones that appear later")
    parser.add_argument("--exclude", default="", help="regular expression of topics not to record (with --all)")
    parser.add_argument("--zstd", action="store_true", help="zstd chunk compression")
    parser.add_argument("--chunk-size", type=int, default=d.chunk_size, help="MCAP chunk size, bytes")
    parser.add_argument("--flush-interval", type=float, default=d.flush_interval_s,
                        help="close a chunk at least this often, seconds (the loss bound on a crash)")
    parser.add_argument("--fsync", action="store_true", help="fsync every chunk (survives power loss)")
    parser.add_argument("--queue-depth", type=int, default=d.queue_depth, help="subscription history depth")
    parser.add_argument("--max-bytes", type=int, default=0, metavar="N",
                        help="stop once the bag file would grow past N bytes (0: until the disk is full)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")
    parser.add_argument("--status-file", default="", help="JSON counts file, rewritten after every chunk")
    parser.add_argument("--stats-period", type=float, default=d.stats_period_s, help="log counts every N s (0: never)")


def run(args: argparse.Namespace) -> int:
    from workcell.env import apply_ros_environment

    cfg = RecorderConfig(
        output=args.output,
        topics=list(args.topics),
        all_topics=args.all,
        exclude=args.exclude,
        zstd=args.zstd,
        chunk_size=args.chunk_size,
        flush_interval_s=args.flush_interval,
        fsync=args.fsync,
        queue_depth=args.queue_depth,
        status_file=args.status_file,
        stats_period_s=args.stats_period,
        max_bytes=args.max_bytes,
    )
    cfg.validate()
    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from workcell.bags.recorder_node import RecorderNode
    from workcell.ros.runner import shutdown_race

    rclpy.init()
    node = None
    try:
        node = RecorderNode(cfg)
        if args.duration > 0:
            def stop() -> None:
                raise _DurationReached

            node.create_timer(args.duration, stop)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # spin(), not a spin_once() loop: rclpy's spin_once keeps a stale wait set and does
        # not see subscriptions created later from a timer (measured: nothing received)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException, _DurationReached):
        pass
    except RuntimeError as exc:
        # seen once in a fresh-clone make test: RCLError "the given context is not valid" from spin() after the
        # SIGINT handler had shut the context down (and the bag was closed, "dropped 0"): exit code 1 before
        if not shutdown_race(exc):
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


class _DurationReached(Exception):
    """Raised by the --duration timer to end the spin."""
