"""`workcell`: one command for everything the stack does.

Subcommands live in their own modules and are imported only when used, so
``workcell --help`` is fast and a broken optional component never breaks the others.
A subcommand module provides ``add_arguments(parser)`` and ``run(args) -> int``.
A group (``train``, ``bench``, ``bag``, ``dataset``) maps names to such modules.

``COMMANDS`` is a registry of module names: the shared library never imports the component
packages (sim_bridge, dreamup3d_perception, apex_tracker, rearrange_planner); their commands
(``dataset generate`` in sim_bridge, ``train``, ``demo``, their benchmarks) are found here by name
and imported when run.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from workcell.errors import WorkcellError

# name -> (module, one-line help)   or   name -> (dict of name -> (module, help), help)
Entry = tuple[str, str]
COMMANDS: dict[str, tuple[object, str]] = {
    "run": ("workcell.cli.run_cmd", "run a package's executable, resolved through the ament index (like `ros2 run`)"),
    "launch": ("workcell.launch.cli", "start the nodes of a ROS 2 YAML launch file as separate processes"),
    "topic": (
        "workcell.ros.topic_cmd",
        "live topics (no ros2cli in the wheels): list, info (publishers, QoS), hz, echo",
    ),
    "service": (
        "workcell.ros.service_cmd",
        "list services, or call one with a YAML request (no ros2cli in the wheels)",
    ),
    "lifecycle": (
        "workcell.cli.lifecycle_cmd",
        "get or change the lifecycle state of a managed node (like `ros2 lifecycle`)",
    ),
    "action": ("workcell.ros.action_cmd", "list actions, or send a goal with a YAML request and print feedback/result"),
    "record": ("workcell.bags.cli_record", "record topics to a rosbag2 MCAP directory"),
    "play": ("workcell.bags.cli_play", "publish a recorded bag with its original timing and QoS"),
    "bag": (
        {
            "info": ("workcell.bags.cli_info", "topics, types, counts, duration, rates and gaps of a bag"),
            "recover": ("workcell.bags.cli_recover", "rebuild a valid bag from one whose recorder was killed"),
        },
        "inspect or recover bags",
    ),
    "replay": ("workcell.bags.cli_replay", "run a perception pipeline over a bag offline and write a new bag"),
    "dataset": (
        {
            "generate": (
                "sim_bridge.datasets.cli_generate",
                "generate a simulated dataset (pushing, tabletop, video3d)",
            ),
            "info": ("workcell.datasets.cli_info", "summarise a generated dataset"),
        },
        "generate and inspect training/evaluation datasets",
    ),
    "evaluate": (
        "workcell.evaluation.cli",
        "score perception output against ground truth; writes metrics.json, report, figures",
    ),
    "train": (
        {
            "dreamup3d": ("dreamup3d_perception.train", "train the DreamUp3D / ObPose model"),
            "apex": ("apex_tracker.train", "train the APEX tracker"),
            "tool_synthesis": (
                "tool_synthesis.train",
                "train the tool-synthesis model (thesis ch. 3): task-driven and task-unaware",
            ),
        },
        "train a model from a named preset",
    ),
    "imagine": (
        "tool_synthesis.cli_imagine",
        "imagine a tool for a reaching-task image: its mesh (.obj, .ply) and the morph (PNG)",
    ),
    "render": ("dreamup3d_perception.render_cli", "render an inferred scene from a novel viewpoint (RGB + depth)"),
    "bench": (
        {
            "sim": ("sim_bridge.bench", "simulator render rate and pick-and-place success"),
            "record": ("workcell.bags.bench", "recorder throughput at 640x480 RGB-D 30 Hz"),
            "dataset": ("sim_bridge.datasets.bench", "dataset generation time"),
            "dreamup3d": ("dreamup3d_perception.bench", "DreamUp3D latency"),
            "apex": ("apex_tracker.bench", "APEX frame rate"),
            "rearrange": ("rearrange_planner.bench", "rearrangement task benchmark (thesis Table 4.4)"),
            "tool_synthesis": ("tool_synthesis.bench", "tool selection and tool imagination (thesis Table 3.1)"),
            "soak": (
                "rearrange_planner.soak",
                "the whole stack for --minutes: RSS per process, perception latency, drops, errors",
            ),
            "transport": (
                "workcell.ros.bench_transport",
                "640x480 RGB-D latency/loss between two processes: shared-memory profile vs DDS defaults",
            ),
        },
        "benchmarks that write their figures to a file",
    ),
    "demo": ("rearrange_planner.demo", "the closed-loop rearrangement demo in simulation (what `make demo` runs)"),
}


def _usage(table: dict[str, tuple[object, str]], prog: str) -> str:
    width = max(len(k) for k in table) + 2
    lines = [f"usage: {prog} <command> [options]", "", "commands:"]
    for name, (_, help_) in table.items():
        lines.append(f"  {name.ljust(width)}{help_}")
    lines += ["", f"`{prog} <command> --help` explains a command's options."]
    return "\n".join(lines)


def _dataset_kind(kind: str) -> str | None:
    """The generate-command module a package registers for dataset ``kind`` (setup.py entry point
    ``workcell.dataset_kinds``: ``KIND = module``), or None (the simulator's kinds)."""
    from importlib.metadata import entry_points

    return next((ep.value for ep in entry_points(group="workcell.dataset_kinds") if ep.name == kind), None)


def dispatch(argv: list[str], table: dict[str, tuple[object, str]], prog: str) -> int:
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage(table, prog))
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in table:
        print(f"{prog}: unknown command {name!r}\n", file=sys.stderr)
        print(_usage(table, prog), file=sys.stderr)
        return 2
    target, help_ = table[name]
    if table is COMMANDS["dataset"][0] and name == "generate" and rest and (kind := _dataset_kind(rest[0])):
        target = kind  # a dataset kind another package generates (entry-point group workcell.dataset_kinds)
    if isinstance(target, dict):
        return dispatch(rest, target, f"{prog} {name}")
    try:
        module = importlib.import_module(str(target))
    except ModuleNotFoundError as exc:
        print(f"{prog} {name}: not available ({exc})", file=sys.stderr)
        return 2
    if hasattr(module, "main_argv"):
        # commands that parse their own argv (e.g. `run`, which forwards --ros-args)
        return int(module.main_argv(rest, prog=f"{prog} {name}") or 0)
    parser = argparse.ArgumentParser(prog=f"{prog} {name}", description=(module.__doc__ or help_).strip())
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    return int(module.run(args) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        return dispatch(argv, COMMANDS, "workcell")
    except WorkcellError as exc:
        print(f"workcell: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
