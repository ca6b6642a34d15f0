"""workcell.launch: YAML launch format and substitutions -> process specs (no processes)."""

from __future__ import annotations

from pathlib import Path

import pytest

from workcell.errors import ConfigError
from workcell.launch.loader import format_param_value, load_launch, parse_cli_args
from workcell.launch.substitutions import SubstitutionContext, substitute

REPO = Path(__file__).resolve().parents[1]


def _prefix(pkg: str) -> str:
    return f"/opt/fake/{pkg}"


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def test_substitutions() -> None:
    ctx = SubstitutionContext(
        variables={"a": "x y", "pkg": "demo", "t": "true"},
        filename=Path("/r/launch/f.launch.yaml"),
        environ={"HOME_X": "/home/x"},
        find_prefix=_prefix,
    )
    assert substitute("no subs", ctx) == "no subs"
    assert substitute("$(var a)/z", ctx) == "x y/z"
    assert substitute("$(find-pkg-share $(var pkg))/config", ctx) == "/opt/fake/demo/share/demo/config"
    assert substitute("$(find-pkg-prefix demo)", ctx) == "/opt/fake/demo"
    assert substitute("$(env HOME_X)", ctx) == "/home/x"
    assert substitute('$(env NOPE "a default")', ctx) == "a default"
    assert substitute("[$(optenv NOPE)]", ctx) == "[]"
    assert substitute("$(dirname)/../config/p.yaml", ctx) == "/r/launch/../config/p.yaml"
    assert substitute("$(filename)", ctx) == "/r/launch/f.launch.yaml"
    assert substitute("$(eval 2 * 3 + 1)", ctx) == "7"
    assert substitute("$(eval (1 + 2) * 3)", ctx) == "9"
    assert substitute("$(not $(var t))", ctx) == "false"
    assert substitute("$(equals $(var pkg) demo)", ctx) == "true"
    assert substitute("$(anon n)", ctx).startswith("n_")
    for bad, msg in [("$(var nope)", "not set"), ("$(env NOPE)", "not set"), ("$(frobnicate x)", "unsupported"),
                     ("$(var a", "unbalanced"), ("$(eval __import__('os'))", "only literals"), ("$(var)", "argument")]:
        with pytest.raises(ConfigError, match=msg):
            substitute(bad, ctx)


def test_format_param_value_is_typed_yaml() -> None:
    assert format_param_value(True, "w") == "true"
    assert format_param_value(3, "w") == "3"
    assert format_param_value(5.0, "w") == "5.0"
    assert format_param_value(1e-5, "w") == "1e-05"
    assert format_param_value("hello", "w") == "hello"
    assert format_param_value("", "w") == "''"
    assert format_param_value("it's: x", "w") == "'it''s: x'"
    assert format_param_value([1, 2.5], "w") == "[1, 2.5]"
    assert format_param_value(["a", "b"], "w") == "[a, b]"
    with pytest.raises(ConfigError, match="empty list"):
        format_param_value([], "w")
    with pytest.raises(ConfigError, match="mixes"):
        format_param_value([1, "a"], "w")


def test_nodes_args_params_remaps_namespaces(tmp_path: Path) -> None:
    cfg = _write(tmp_path, "config/p.yaml", "/**:\n  ros__parameters:\n    width: 64\n")
    f = _write(tmp_path, "launch/main.launch.yaml", """
launch:
- arg: {name: rate, default: "10.0", description: publish rate}
- arg: {name: ns, default: cam}
- arg: {name: use_b, default: "false"}
- let: {name: topic, value: "$(var ns)/image"}
- set_parameter: {name: use_sim_time, value: true}
- node:
    pkg: workcell
    exec: probe_talker
    name: talker
    namespace: $(var ns)
    args: "--flag 'two words'"
    ros_args: "--log-level debug"
    param:
    - from: $(dirname)/../config/p.yaml
    - {name: rate_hz, value: $(var rate)}
    - {name: label, value: "plain text"}
    - {name: count, value: 3}
    - {name: grid, param: [{name: size, value: [1, 2]}]}
    remap:
    - {from: image, to: $(var topic)}
    env:
    - {name: FOO, value: bar}
- node: {pkg: workcell, exec: probe_listener, name: b, if: $(var use_b)}
- node: {pkg: workcell, exec: probe_listener, name: c, unless: $(var use_b)}
- group:
    children:
    - push-ros-namespace: {namespace: outer}
    - let: {name: ns, value: changed}
    - node: {pkg: workcell, exec: probe_listener, name: inner, namespace: deeper}
    - node: {pkg: workcell, exec: probe_listener, name: absolute, namespace: /abs}
- node: {pkg: workcell, exec: probe_listener, name: after, namespace: $(var ns)}
""")
    plan = load_launch(f, {"rate": "30", "ns": "/probe"}, find_prefix=_prefix)
    names = [p.name for p in plan.processes]
    assert names == ["talker", "c", "inner", "absolute", "after"]
    t = plan.processes[0]
    assert (t.package, t.executable, t.namespace, t.label) == ("workcell", "probe_talker", "/probe", "probe/talker")
    assert t.env == {"FOO": "bar"}
    cmd = t.command(["/bin/probe_talker"])
    assert cmd[:4] == ["/bin/probe_talker", "--flag", "two words", "--ros-args"]
    ros = cmd[4:]
    assert ros == [
        "-r", "__node:=talker", "-r", "__ns:=/probe",
        "-p", "use_sim_time:=true",
        "--params-file", str(cfg.resolve()),
        "-p", "rate_hz:=30", "-p", "label:=plain text", "-p", "count:=3", "-p", "grid.size:=[1, 2]",
        "-r", "image:=/probe/image",
        "--log-level", "debug",
    ]
    by = {p.name: p for p in plan.processes}
    assert by["inner"].namespace == "/outer/deeper" and by["absolute"].namespace == "/abs"
    assert by["after"].namespace == "/probe"  # the group's let stayed in the group (scoped)
    assert plan.declared["rate"].description == "publish rate" and plan.variables["rate"] == "30"


def test_include_passes_args_and_is_scoped(tmp_path: Path) -> None:
    _write(tmp_path, "sub/child.launch.yaml", """
launch:
- arg: {name: who, default: nobody}
- arg: {name: level, default: info}
- let: {name: leaked, value: "yes"}
- node: {pkg: workcell, exec: probe_talker, name: $(var who), ros_args: "--log-level $(var level)"}
""")
    f = _write(tmp_path, "main.launch.yaml", """
launch:
- arg: {name: level, default: warn}
- include:
    file: $(dirname)/sub/child.launch.yaml
    arg: [{name: who, value: alice}]
- include: {file: sub/child.launch.yaml}
- node: {pkg: workcell, exec: probe_listener, name: "x$(optenv NOPE_NOT_SET)", if: "$(equals $(var level) warn)"}
""")
    plan = load_launch(f, {}, find_prefix=_prefix)
    assert [p.name for p in plan.processes] == ["alice", "nobody", "x"]
    assert plan.processes[0].ros_args == ["--log-level", "warn"]  # the parent's value reaches the include
    assert "leaked" not in plan.variables
    plan = load_launch(f, {"level": "debug"}, find_prefix=_prefix)
    assert [p.name for p in plan.processes] == ["alice", "nobody"]


def test_the_shipped_probe_launch_file_resolves() -> None:
    plan = load_launch(REPO / "ros_ws/launch/probe.launch.yaml", {"result_path": "/tmp/x.json"})
    assert {p.executable for p in plan.processes} == {"probe_talker", "probe_listener"}
    for p in plan.processes:
        files = [e[1] for e in p.ros_params if e[0] == "file"]
        assert files and all(Path(x).is_file() for x in files)
    from workcell.launch.runner import resolve_commands

    for _, argv in resolve_commands(plan):
        assert Path(argv[0]).is_file() and "--ros-args" in argv


@pytest.mark.parametrize(
    "text,match",
    [
        ("launch:\n- node: {pkg: workcell, exec: probe_talker, bogus: 1}\n", "unknown node attribute 'bogus'"),
        ("launch:\n- frobnicate: {}\n", "unsupported launch entity 'frobnicate'"),
        ("launch:\n- arg: {name: must}\n", "required"),
        ("launch:\n- node: {pkg: workcell, exec: x, param: [{from: /no/such/file.yaml}]}\n", "does not exist"),
        ("launch:\n- node: {pkg: workcell, exec: x, param: [{name: p}]}\n", "needs a value"),
        ("launch:\n- node: {pkg: workcell, exec: x, remap: [{from: a}]}\n", "from and to"),
        ("launch:\n  - node: {pkg: [unclosed\n", "not valid YAML"),
        ("nodes: []\n", "top-level 'launch:'"),
        ("launch:\n- include: {file: $(filename)}\n", "includes itself"),
        ("launch:\n- node: {pkg: workcell, exec: x, on_exit: restart}\n", "on_exit"),
    ],
)
def test_bad_launch_files_give_clear_errors(tmp_path: Path, text: str, match: str) -> None:
    f = _write(tmp_path, "bad.launch.yaml", text)
    with pytest.raises(ConfigError, match=match):
        load_launch(f, {}, find_prefix=_prefix)


def test_bad_param_file_and_cli_args(tmp_path: Path) -> None:
    _write(tmp_path, "notparams.yaml", "just: a mapping\n")
    f = _write(tmp_path, "l.launch.yaml", "launch:\n- node: {pkg: w, exec: x, param: [{from: $(dirname)/notparams.yaml}]}\n")
    with pytest.raises(ConfigError, match="not a ROS 2 parameter file"):
        load_launch(f, {}, find_prefix=_prefix)
    assert parse_cli_args(["a:=1", "b:=x:=y"]) == {"a": "1", "b": "x:=y"}
    with pytest.raises(ConfigError, match="name:=value"):
        parse_cli_args(["a=1"])
    ok = _write(tmp_path, "ok.launch.yaml", "launch:\n- arg: {name: a, default: '1'}\n")
    assert "not declared" in load_launch(ok, {"zzz": "1"}).warnings[0]


def test_xml_launch_files_give_the_same_plan_as_yaml(tmp_path: Path) -> None:
    _write(tmp_path, "config/p.yaml", "/**:\n  ros__parameters:\n    width: 64\n")
    _write(tmp_path, "child.launch.xml", '<launch><arg name="who" default="n"/>'
                                         '<node pkg="workcell" exec="probe_listener" name="$(var who)"/></launch>')
    y = _write(tmp_path, "a.launch.yaml", """
launch:
- arg: {name: rate, default: "10.0", description: publish rate}
- node:
    pkg: workcell
    exec: probe_talker
    name: talker
    namespace: /probe
    on_exit: shutdown
    param:
    - {from: $(dirname)/config/p.yaml}
    - {name: rate_hz, value: $(var rate)}
    - {name: sizes, value: [1, 2]}
    - {name: grid, param: [{name: enabled, value: "true"}]}
    remap: [{from: image, to: camera/image_raw}]
    env: [{name: FOO, value: bar}]
- group:
    scoped: false
    children:
    - push-ros-namespace: {namespace: sim}
    - include: {file: $(dirname)/child.launch.xml, arg: [{name: who, value: alice}]}
""")
    x = _write(tmp_path, "a.launch.xml", """<launch>
  <arg name="rate" default="10.0" description="publish rate"/>
  <node pkg="workcell" exec="probe_talker" name="talker" namespace="/probe" on_exit="shutdown">
    <param from="$(dirname)/config/p.yaml"/>
    <param name="rate_hz" value="$(var rate)"/>
    <param name="sizes" value="1,2" value-sep=","/>
    <param name="grid"><param name="enabled" value="true"/></param>
    <remap from="image" to="camera/image_raw"/>
    <env name="FOO" value="bar"/>
  </node>
  <group scoped="false">
    <push-ros-namespace namespace="sim"/>
    <include file="$(dirname)/child.launch.xml"><arg name="who" value="alice"/></include>
  </group>
</launch>
""")
    py, px = load_launch(y, {"rate": "5.5"}, find_prefix=_prefix), load_launch(x, {"rate": "5.5"}, find_prefix=_prefix)
    assert [p.command(["exe"]) for p in py.processes] == [p.command(["exe"]) for p in px.processes]
    assert [(p.label, p.env, p.on_exit) for p in py.processes] == [(p.label, p.env, p.on_exit) for p in px.processes]
    assert py.processes[1].label == "sim/alice"
    assert "-p" in py.processes[0].command(["exe"]) and "sizes:=[1, 2]" in py.processes[0].command(["exe"])
    bad = _write(tmp_path, "bad.launch.xml", "<launch><node pkg='a' exec='b'><frob/></node></launch>")
    with pytest.raises(ConfigError, match="cannot contain <frob>"):
        load_launch(bad, {}, find_prefix=_prefix)
    broken = _write(tmp_path, "broken.launch.xml", "<launch><node></launch>")
    with pytest.raises(ConfigError, match="not valid XML"):
        load_launch(broken, {}, find_prefix=_prefix)
    with pytest.raises(ConfigError, match="Python launch files"):
        load_launch(_write(tmp_path, "x.launch.py", "print(1)\n"), {}, find_prefix=_prefix)


def test_non_string_attributes_are_noted_as_ros2_launch_incompatible(tmp_path: Path) -> None:
    f = _write(tmp_path, "w.launch.yaml", """
launch:
- arg: {name: rate, default: 10.0}
- set_parameter: {name: use_sim_time, value: true}
- node: {pkg: workcell, exec: probe_talker, name: t, if: true, param: [{name: rate_hz, value: 5.0}]}
""")
    plan = load_launch(f, {}, find_prefix=_prefix)
    assert plan.variables["rate"] == "10.0" and plan.processes[0].name == "t"
    text = "\n".join(plan.warnings)
    assert len(plan.warnings) == 3, text
    assert 'arg rate default: ros2 launch needs a string here, write "10.0"' in text
    assert 'value: ros2 launch needs a string here, write "true"' in text and "if: ros2 launch" in text
