"""Find a package's executable the way ``ros2 run`` does, plus our pip-installed packages.

Order:
1. ``<prefix>/lib/<package>/<executable>`` where ``<prefix>`` is the package's prefix in the
   ament index (what colcon installs, and where ``ros2 run`` looks);
2. the ``console_scripts`` entry points of the Python distribution named like the package
   (pip puts those in ``<venv>/bin``, not under ``lib/<package>``): only scripts that belong
   to that package are found, never an unrelated executable of the same name on PATH.

No rclpy: only ament_index_python and importlib.metadata.
"""

from __future__ import annotations

import difflib
import importlib.metadata as md
import os
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

from workcell.env import ros_environment
from workcell.errors import WorkcellError


class ExecutableNotFound(WorkcellError):
    """The package is not in the ament index, or it has no such executable."""


@dataclass(frozen=True)
class Executable:
    """A resolved executable: the argv prefix that runs it and where it came from."""

    package: str
    name: str
    argv: tuple[str, ...]
    source: str  # "lib" (ament prefix/lib/<pkg>) or "entry_point" (console script)


def _ament_index():
    """ament_index_python with AMENT_PREFIX_PATH filled in (the venv by default)."""
    env = ros_environment()
    os.environ["AMENT_PREFIX_PATH"] = env["AMENT_PREFIX_PATH"]
    from ament_index_python import packages

    return packages


def known_packages() -> dict[str, str]:
    """{package: prefix} of every package in the ament index."""
    return dict(_ament_index().get_packages_with_prefixes())


def package_prefix(package: str) -> str:
    """The ament prefix of ``package``; ExecutableNotFound (with close matches) if unknown."""
    packages = known_packages()
    if package not in packages:
        close = difflib.get_close_matches(package, packages, n=5, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        ours = sorted(p for p in packages if _console_scripts(p))
        raise ExecutableNotFound(
            f"package {package!r} not found in the ament index ({len(packages)} packages on AMENT_PREFIX_PATH){hint} "
            f"packages with executables here: {', '.join(ours) or 'none'}"
        )
    return packages[package]


def _lib_executables(prefix: str, package: str) -> dict[str, Path]:
    d = Path(prefix) / "lib" / package
    if not d.is_dir():
        return {}
    return {p.name: p for p in sorted(d.iterdir()) if p.is_file() and os.access(p, os.X_OK)}


def _console_scripts(package: str) -> dict[str, md.EntryPoint]:
    try:
        dist = md.distribution(package)
    except md.PackageNotFoundError:
        return {}
    return {ep.name: ep for ep in dist.entry_points if ep.group == "console_scripts"}


def list_executables(package: str) -> list[str]:
    """Names of the executables of ``package`` (lib/<package> and its console scripts)."""
    prefix = package_prefix(package)
    return sorted(set(_lib_executables(prefix, package)) | set(_console_scripts(package)))


def resolve_executable(package: str, executable: str) -> Executable:
    """Resolve ``package``/``executable``; ExecutableNotFound listing what exists otherwise."""
    prefix = package_prefix(package)
    lib = _lib_executables(prefix, package)
    if executable in lib:
        return Executable(package, executable, (str(lib[executable]),), "lib")
    scripts = _console_scripts(package)
    if executable in scripts:
        ep = scripts[executable]
        script = Path(sysconfig.get_path("scripts")) / executable
        if script.is_file() and os.access(script, os.X_OK):
            return Executable(package, executable, (str(script),), "entry_point")
        # no wrapper script (e.g. installed elsewhere): call the entry point with this interpreter
        module, _, attr = ep.value.partition(":")
        code = (
            f"import importlib, sys\nf = importlib.import_module({module.strip()!r})\n"
            f"for a in {attr.strip()!r}.split('.'):\n    f = getattr(f, a)\nsys.argv[0] = {executable!r}\nsys.exit(f())"
        )
        return Executable(package, executable, (sys.executable, "-c", code), "entry_point")
    available = sorted(set(lib) | set(scripts))
    raise ExecutableNotFound(
        f"package {package!r} has no executable {executable!r}; "
        + (f"its executables: {', '.join(available)}" if available else "it has no executables")
    )
