#!/usr/bin/env python3
"""Compare `workcell launch` with upstream ROS 2 launch on our launch files (nothing is started).

For each launch file, the processes that upstream `launch` + `launch_ros` (what `ros2 launch`
runs) would start are computed by visiting the parsed description without running its event
loop, and compared with `workcell.launch.loader.load_launch`: executable name, node name,
namespace, parameters (upstream writes each name/value into a temporary params file; both
sides are reduced to ordered (name, typed value) pairs and params-file paths), remappings
and extra arguments.

Needs `launch`, `launch_yaml`, `launch_xml` and `launch_ros` importable (a ROS 2 Jazzy
install: `source /opt/ros/jazzy/setup.bash`), and the packages' executables installed where
`ros2 run` finds them (<prefix>/lib/<pkg>/, as colcon installs them).

    python3 scripts/check_launch_upstream.py ros_ws/launch/*.launch.yaml [name:=value ...]

Exit code 0 when every file gives the same processes, 1 otherwise.

Without a ROS install (as on the development machine), the upstream Jazzy sources work too:
launch 3.4.3 (launch, launch_yaml, launch_xml), launch_ros 0.26.6 and osrf_pycommon on
PYTHONPATH, with dist-info entry points for the frontends, a stub composition_interfaces
module, a prefix holding share/launch/frontend/grammar.lark and lib/<pkg>/<exe> links to
the venv's console scripts put first on AMENT_PREFIX_PATH. Nothing of that is shipped.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "workcell"))


def _typed(text: str):  # noqa: ANN202
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def canonical(argv: list[str]) -> dict:
    """argv of a node process -> {exe, args, name, ns, params, remaps, other}."""
    exe = Path(argv[0]).name
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        args, ros = argv[1:i], argv[i + 1 :]
    else:
        args, ros = argv[1:], []
    out = {"exe": exe, "args": args, "name": None, "ns": None, "params": [], "remaps": [], "other": []}
    k = 0
    while k < len(ros):
        flag = ros[k]
        val = ros[k + 1] if k + 1 < len(ros) else ""
        if flag in ("-r", "--remap"):
            a, _, b = val.partition(":=")
            if a == "__node":
                out["name"] = b
            elif a == "__ns":
                out["ns"] = b
            else:
                out["remaps"].append((a, b))
            k += 2
        elif flag in ("-p", "--param"):
            a, _, b = val.partition(":=")
            out["params"].append((a, _typed(b)))
            k += 2
        elif flag == "--params-file":
            path = Path(val)
            if path.name.startswith("launch_params_"):  # upstream's temporary file for name/value params
                data = yaml.safe_load(path.read_text()) or {}
                for _node, body in data.items():
                    for name, value in _flatten(body.get("ros__parameters", {})):
                        out["params"].append((name, value))
            else:
                out["params"].append(("<file>", str(path.resolve())))
            k += 2
        elif flag == "--ros-args":
            k += 1
        else:
            out["other"].append(flag)
            k += 1
    return out


def _flatten(d: dict, prefix: str = ""):  # noqa: ANN202
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def upstream_commands(path: Path, args: dict[str, str]) -> list[list[str]]:
    from launch import LaunchContext, LaunchDescription
    from launch.actions import IncludeLaunchDescription
    from launch.actions.execute_local import ExecuteLocal
    from launch.launch_description_sources import AnyLaunchDescriptionSource

    async def _never_start(self, context) -> None:  # noqa: ANN001 - replaces the coroutine that spawns
        return None

    ExecuteLocal._ExecuteLocal__execute_process = _never_start  # nothing is ever started

    ld = LaunchDescription([IncludeLaunchDescription(AnyLaunchDescriptionSource(str(path.resolve())),
                                                     launch_arguments=list(args.items()))])
    ctx = LaunchContext(argv=[f"{k}:={v}" for k, v in args.items()])
    loop = asyncio.new_event_loop()
    ctx._set_asyncio_loop(loop)  # the processes are scheduled on it, never started
    cmds: list[list[str]] = []

    def visit(entity) -> None:  # noqa: ANN001
        subs = entity.visit(ctx)
        pd = getattr(entity, "process_description", None)
        if pd is not None and getattr(pd, "final_cmd", None):
            cmds.append(list(pd.final_cmd))
        for s in subs or []:
            visit(s)

    try:
        visit(ld)
    finally:
        pending = asyncio.all_tasks(loop)
        if pending:  # the no-op replacements: let them finish
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        loop.close()
    return cmds


def ours(path: Path, args: dict[str, str]) -> list[list[str]]:
    from workcell.launch.loader import load_launch
    from workcell.launch.runner import resolve_commands

    return [argv for _, argv in resolve_commands(load_launch(path, args))]


def main(argv: list[str]) -> int:
    files = [Path(a) for a in argv if ":=" not in a]
    args = dict(a.split(":=", 1) for a in argv if ":=" in a)
    if not files:
        print(__doc__)
        return 2
    bad = 0
    for f in files:
        required = {}
        data = yaml.safe_load(f.read_text()) if f.suffix != ".xml" else {"launch": []}
        for e in data.get("launch", []):
            if "arg" in e and "default" not in e["arg"]:
                required[e["arg"]["name"]] = "placeholder"
        a = {**required, **args}
        up = [canonical(c) for c in upstream_commands(f, a)]
        us = [canonical(c) for c in ours(f, a)]
        if up == us:
            print(f"same   {f} ({len(us)} process(es))")
        else:
            bad += 1
            print(f"DIFFER {f}")
            for x, y in zip(up, us):
                if x != y:
                    print(f"  upstream: {x}\n  ours:     {y}")
            if len(up) != len(us):
                print(f"  upstream starts {len(up)} process(es), ours {len(us)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
