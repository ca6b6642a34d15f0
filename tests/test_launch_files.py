"""Every shipped launch file (ros_ws/launch/*.launch.yaml) loads, and its nodes resolve.

For each file: the YAML launch format parses with the declared defaults (required arguments
get a placeholder), every node's package/executable resolves through the ament index,
every `from:` parameter file exists and is a ROS 2 parameter file, and the file only uses
substitutions and entities that `ros2 launch` also understands. Component authors get
this check for their launch files for free.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from workcell.launch.loader import load_launch
from workcell.launch.runner import resolve_commands

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / "ros_ws" / "launch").glob("*.launch.yaml"))
XML_LAUNCH_FILES = sorted((REPO / "ros_ws" / "launch").glob("*.launch.xml"))
CONFIG_FILES = sorted((REPO / "ros_ws" / "config").glob("*.yaml"))

# substitutions and entities of launch / launch_ros (Jazzy) that we also implement
UPSTREAM_SUBSTITUTIONS = {"var", "env", "optenv", "find-pkg-share", "find-pkg-prefix", "dirname", "filename",
                          "anon", "eval", "not", "and", "or", "equals", "not-equals"}
UPSTREAM_ENTITIES = {"arg", "let", "node", "include", "group", "push-ros-namespace", "set_env", "unset_env",
                     "set_parameter", "executable"}


def _required_args(path: Path) -> dict[str, str]:
    data = yaml.safe_load(path.read_text())
    return {e["arg"]["name"]: "placeholder" for e in data["launch"] if "arg" in e and "default" not in e["arg"]}


def _entities(items: list) -> set[str]:
    out = set()
    for e in items or []:
        for k, v in e.items():
            out.add(k)
            if isinstance(v, dict) and isinstance(v.get("children"), list):
                out |= _entities(v["children"])
    return out


def test_there_are_launch_files() -> None:
    assert LAUNCH_FILES, "ros_ws/launch has no *.launch.yaml"


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=[p.name for p in LAUNCH_FILES])
def test_launch_file_loads_and_resolves(path: Path) -> None:
    text = path.read_text()
    subs = set(re.findall(r"\$\(\s*([A-Za-z-]+)", text))
    assert subs <= UPSTREAM_SUBSTITUTIONS, f"substitutions ros2 launch lacks: {subs - UPSTREAM_SUBSTITUTIONS}"
    assert _entities(yaml.safe_load(text)["launch"]) <= UPSTREAM_ENTITIES
    plan = load_launch(path, _required_args(path))
    assert plan.processes, f"{path.name} starts nothing"
    assert not plan.warnings, plan.warnings  # e.g. a YAML number where ros2 launch wants a string
    for spec, argv in resolve_commands(plan):
        assert Path(argv[0]).exists(), f"{spec.label}: {argv[0]}"
        for entry in spec.ros_params:
            if entry[0] == "file":
                assert Path(entry[1]).is_file()


@pytest.mark.parametrize("path", XML_LAUNCH_FILES, ids=[p.name for p in XML_LAUNCH_FILES])
def test_xml_launch_file_loads_and_resolves(path: Path) -> None:
    plan = load_launch(path, {})
    assert plan.processes, f"{path.name} starts nothing"
    for spec, argv in resolve_commands(plan):
        assert Path(argv[0]).exists(), f"{spec.label}: {argv[0]}"


@pytest.mark.parametrize("path", CONFIG_FILES, ids=[p.name for p in CONFIG_FILES])
def test_parameter_files_are_ros2_parameter_files(path: Path) -> None:
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict) and data, f"{path.name} is empty"

    def check(key: str, body: object) -> None:  # <node>: ros__parameters, or nested namespaces
        assert isinstance(body, dict) and body, f"{path.name}: {key} is not a mapping"
        if "ros__parameters" in body:
            assert set(body) == {"ros__parameters"}, f"{path.name}: {key} mixes ros__parameters with {set(body)}"
            assert isinstance(body["ros__parameters"], dict)
        else:
            for k, v in body.items():
                check(f"{key}/{k}", v)

    for node, body in data.items():
        check(node, body)


def _installed_by() -> dict[Path, list[tuple[str, str]]]:
    """{source file: [(package, share-relative path), ...]} from every package's setup.py data_files."""
    import os
    import runpy

    import setuptools

    out: dict[Path, list[tuple[str, str]]] = {}
    real_setup = setuptools.setup
    try:
        for setup_py in sorted((REPO / "src").glob("*/setup.py")):
            kwargs: dict = {}
            setuptools.setup = lambda **kw: kwargs.update(kw)  # noqa: B023 - read the arguments only
            cwd = os.getcwd()
            os.chdir(setup_py.parent)
            try:
                runpy.run_path(str(setup_py), run_name="__main__")
            finally:
                os.chdir(cwd)
            pkg = kwargs["name"]
            for dest, files in kwargs.get("data_files", []):
                if not dest.startswith(f"share/{pkg}"):
                    continue
                for f in files:
                    rel = str(Path(dest).relative_to(f"share/{pkg}") / Path(f).name)
                    out.setdefault((setup_py.parent / f).resolve(), []).append((pkg, rel))
    finally:
        setuptools.setup = real_setup
    return out


def test_every_launch_and_parameter_file_is_installed_by_one_package() -> None:
    """Each file of ros_ws/launch and ros_ws/config goes to share/<package>/launch or /config of exactly one
    package (setup.py data_files), and the ament index finds it there: in the venv, through the links
    scripts/setup.sh makes, which lead back to the file in the checkout."""
    from workcell.paths import package_file

    installed = _installed_by()
    for path in LAUNCH_FILES + XML_LAUNCH_FILES + CONFIG_FILES:
        where = installed.get(path.resolve(), [])
        assert len(where) == 1, f"{path.name} is installed by {where or 'no package'}"
        pkg, rel = where[0]
        assert rel == f"{path.parent.name}/{path.name}"
        assert package_file(pkg, *Path(rel).parts).resolve() == path.resolve(), "run scripts/setup.sh"
    for model in ("dreamup3d_cpu", "apex_cpu", "tool_synthesis_cpu"):
        assert any(p == (REPO / "models" / model / "model.pt").resolve() for p in installed), model
