"""Start the nodes of a ROS 2 YAML (or XML) launch file as separate processes (like `ros2 launch`).

Each node runs as its own process with its name, namespace, parameters (-p and
--params-file) and remappings passed as --ros-args; its output is streamed prefixed
with [namespace/name]. Ctrl-C or SIGTERM stops every node (SIGINT, then SIGTERM, then
SIGKILL after timeouts). The command exits non-zero if a node dies unexpectedly.

examples:
  workcell launch ros_ws/launch/probe.launch.yaml
  workcell launch ros_ws/launch/probe.launch.yaml rate_hz:=30.0 ns:=/probe2
  workcell launch workcell probe.launch.yaml          (a package's share/<pkg>/launch/)
  workcell launch --print ros_ws/launch/probe.launch.yaml
  workcell launch --show-args ros_ws/launch/probe.launch.yaml
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from workcell.errors import ConfigError
from workcell.launch.loader import load_launch, parse_cli_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("target", nargs="+", metavar="FILE | PACKAGE FILE",
                        help="a .launch.yaml (or .launch.xml) path, or a package and a launch file in its share directory, "
                             "followed by launch arguments name:=value")
    parser.add_argument("--print", action="store_true", dest="print_only",
                        help="print the resolved command of every process and exit")
    parser.add_argument("--show-args", action="store_true", help="list the launch arguments (defaults, descriptions) and exit")
    parser.add_argument("--sigint-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait after SIGINT before SIGTERM (default 5)")
    parser.add_argument("--sigterm-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait after SIGTERM before SIGKILL (default 5)")


def find_launch_file(words: list[str]) -> Path:
    """``[file]`` or ``[package, file]`` -> the launch file's path (ConfigError if absent)."""
    if len(words) == 1:
        p = Path(words[0])
        if not p.is_file():
            raise ConfigError(f"launch file {p} does not exist")
        return p
    if len(words) == 2:
        from workcell.launch.resolve import package_prefix

        share = Path(package_prefix(words[0])) / "share" / words[0]
        direct = share / words[1]
        if direct.is_file():
            return direct
        hits = sorted(share.rglob(words[1])) if share.is_dir() else []
        if not hits:
            raise ConfigError(f"no launch file {words[1]!r} in {share}")
        return hits[0]
    raise ConfigError(f"expected FILE or PACKAGE FILE before the name:=value arguments, got {words}")


def run(args: argparse.Namespace) -> int:
    words = [t for t in args.target if ":=" not in t]
    launch_args = parse_cli_args([t for t in args.target if ":=" in t])
    path = find_launch_file(words)
    plan = load_launch(path, launch_args)
    if args.show_args:
        if not plan.declared:
            print(f"{path} declares no arguments")
        for a in plan.declared.values():
            default = "(required)" if a.default is None else f"default: {a.default!r}"
            where = "" if Path(a.file).resolve() == plan.file else f"    [{Path(a.file).name}]"
            value = plan.variables.get(a.name, a.default if a.default is not None else "")
            print(f"{a.name}:={value}    {default}    {a.description}{where}")
        return 0
    if args.print_only:
        from workcell.launch.runner import resolve_commands

        for w in plan.warnings:
            print(f"# warning: {w}")
        for spec, argv in resolve_commands(plan):
            env = "".join(f"{k}={shlex.quote(v)} " for k, v in spec.env.items())
            print(f"# {spec.label}\n{env}{shlex.join(argv)}")
        return 0
    from workcell.launch.runner import Launcher, RunnerConfig

    cfg = RunnerConfig(sigint_timeout_s=args.sigint_timeout, sigterm_timeout_s=args.sigterm_timeout)
    return Launcher(plan, cfg).run()
