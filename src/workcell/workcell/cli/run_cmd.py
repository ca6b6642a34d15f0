"""Run a package's executable, resolved through the ament index (like `ros2 run`).

usage: workcell run [-h] [--list] [--prefix CMD] <package> <executable> [args ...] [--ros-args ...]

The executable is looked up in <prefix>/lib/<package>/ (as colcon installs it), then among
the console scripts of the Python distribution of that package (pip installs them in the
venv's bin/). Everything after <executable> is passed on unchanged, including --ros-args.
The process gets the workcell ROS environment (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unless set, AMENT_PREFIX_PATH, the shared-memory Fast DDS profile) and replaces this one,
so signals reach it directly and its exit code is the command's.

options:
  -h, --help     show this help and exit
  --list         list the executables of <package> (or the packages that have executables)
  --prefix CMD   prefix the command line, e.g. --prefix 'nice -n 10' (split like a shell)

examples:
  workcell run workcell probe_talker --ros-args -r __node:=talker -p rate_hz:=5.0
  workcell run sim_bridge sim_bridge --ros-args --params-file ros_ws/config/sim_bridge.yaml
"""

from __future__ import annotations

import os
import shlex
import sys

from workcell.env import ros_environment
from workcell.launch.resolve import known_packages, list_executables, resolve_executable


def _usage() -> str:
    return (__doc__ or "").strip()


def main_argv(argv: list[str], prog: str = "workcell run") -> int:
    """Parse ``argv`` (options only before <package>), resolve, then exec. Returns on error only."""
    argv = list(argv)
    prefix: list[str] = []
    list_only = False
    while argv and argv[0].startswith("-"):
        opt = argv.pop(0)
        if opt in ("-h", "--help"):
            print(_usage().replace("workcell run", prog, 1))
            return 0
        if opt == "--list":
            list_only = True
        elif opt == "--prefix" and argv:
            prefix = shlex.split(argv.pop(0))
        elif opt.startswith("--prefix="):
            prefix = shlex.split(opt.split("=", 1)[1])
        else:
            print(f"{prog}: error: unknown option {opt!r} (options go before <package>)", file=sys.stderr)
            return 2
    if list_only:
        if argv:
            print("\n".join(list_executables(argv[0])))
        else:
            for pkg in sorted(known_packages()):
                try:
                    exes = list_executables(pkg)
                except Exception:  # noqa: BLE001 - listing is best effort
                    continue
                if exes:
                    print(f"{pkg}: {' '.join(exes)}")
        return 0
    if len(argv) < 2:
        print(f"{prog}: error: expected <package> <executable> (see {prog} --help)", file=sys.stderr)
        return 2
    package, executable, rest = argv[0], argv[1], argv[2:]
    exe = resolve_executable(package, executable)  # ExecutableNotFound -> one-line error from the dispatcher
    cmd = [*prefix, *exe.argv, *rest]
    env = ros_environment()
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execvpe(cmd[0], cmd, env)
    except OSError as exc:
        print(f"{prog}: error: cannot start {cmd[0]}: {exc.strerror}", file=sys.stderr)
        return 126
    return 0  # not reached
