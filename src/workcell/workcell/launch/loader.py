"""ROS 2 YAML launch files -> a ``LaunchPlan`` (which processes to start, with what arguments).

Pure: no processes are started here, so the whole format is unit tested. The accepted
format is the one ``ros2 launch`` reads from ``*.launch.yaml`` (launch_yaml + launch_ros):

    launch:
    - arg: {name: rate, default: "10.0", description: "publish rate (Hz)"}
    - let: {name: ns, value: "/probe"}
    - node:
        pkg: workcell
        exec: probe_talker
        name: talker
        namespace: $(var ns)
        output: screen
        args: "--extra word"             # before --ros-args
        ros_args: "--log-level debug"    # inside --ros-args
        param:
        - {name: rate_hz, value: $(var rate)}
        - {from: $(dirname)/../config/probe.yaml}
        - {name: group, param: [{name: sub, value: 1}]}   # -> group.sub
        remap:
        - {from: image, to: /camera/image}
        env:
        - {name: FOO, value: bar}
    - include:
        file: $(dirname)/other.launch.yaml
        arg: [{name: x, value: "1"}]
    - group:
        scoped: true
        children:
        - push-ros-namespace: {namespace: sim}
        - node: {...}
    - set_env: {name: X, value: "1"}
    - set_parameter: {name: use_sim_time, value: true}   # for the nodes that follow
    - executable: {cmd: "echo hi", name: hello}

Every entity may carry ``if:`` / ``unless:``. ``respawn: true`` (with ``respawn_delay`` in
seconds) restarts a node or executable that ends while the launch is not stopping.
"""

from __future__ import annotations

import json
import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from workcell.errors import ConfigError
from workcell.launch.substitutions import SubstitutionContext, evaluate_condition, substitute


@dataclass(frozen=True)
class LaunchArg:
    """A declared launch argument: its default (None = required) and description."""

    name: str
    default: str | None
    description: str
    file: str


@dataclass
class NodeProcess:
    """One process to start.

    package/executable: resolved through the ament index (None package: ``cmd`` is used as is).
    name/namespace: the node name and absolute namespace ('' = not set).
    ros_params: ordered ("file", path) or ("value", name, formatted value) entries.
    """

    package: str | None
    executable: str
    name: str = ""
    namespace: str = ""
    ros_params: list[tuple[str, ...]] = field(default_factory=list)
    remaps: list[tuple[str, str]] = field(default_factory=list)
    args: list[str] = field(default_factory=list)
    ros_args: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    unset_env: list[str] = field(default_factory=list)
    launch_prefix: list[str] = field(default_factory=list)
    output: str = "screen"
    on_exit: str = ""  # "shutdown": stop the launch when this process ends
    respawn: bool = False  # restart when it ends on its own
    respawn_delay_s: float = 0.0
    cmd: list[str] = field(default_factory=list)  # for `executable:` entities
    label: str = ""
    source: str = ""

    def ros_arguments(self) -> list[str]:
        """The ``--ros-args ...`` part (empty when there is nothing to pass)."""
        out: list[str] = []
        if self.name:
            out += ["-r", f"__node:={self.name}"]
        if self.namespace:
            out += ["-r", f"__ns:={self.namespace}"]
        for entry in self.ros_params:
            if entry[0] == "file":
                out += ["--params-file", entry[1]]
            else:
                out += ["-p", f"{entry[1]}:={entry[2]}"]
        for a, b in self.remaps:
            out += ["-r", f"{a}:={b}"]
        out += self.ros_args
        return ["--ros-args", *out] if out else []

    def command(self, executable_argv: list[str] | tuple[str, ...]) -> list[str]:
        """Full argv given the resolved executable's argv."""
        if self.package is None:
            return [*self.launch_prefix, *self.cmd]
        return [*self.launch_prefix, *executable_argv, *self.args, *self.ros_arguments()]


@dataclass
class LaunchPlan:
    """The result of reading a launch file: processes, declared args, final variables."""

    file: Path
    processes: list[NodeProcess]
    declared: dict[str, LaunchArg]
    variables: dict[str, str]
    warnings: list[str]


# --- parameter values ------------------------------------------------------------------------
def _typed(text: str) -> Any:
    """A substituted string parameter value -> typed value, as launch_ros does (YAML rules)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None and text.strip() in ("", "~", "null", "Null", "NULL"):
        return text
    if isinstance(value, (bool, int, float, str, list)):
        return value
    return text


def format_param_value(value: Any, where: str) -> str:
    """A typed parameter value -> the text after ``-p name:=`` (YAML, parsed by rcl)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where}: parameter value {value} is not finite")
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        typed = _typed(value)
        if isinstance(typed, str) and typed == value and value and not any(c in value for c in ":#[]{},'\"&*!|>%@`") \
                and value.strip() == value:
            return value
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}: an empty list parameter has no type; give at least one element")
        kinds = {type(v) for v in value}
        if len(kinds) > 1 and not kinds <= {int, float}:
            raise ConfigError(f"{where}: list parameter mixes types {sorted(k.__name__ for k in kinds)}")
        return "[" + ", ".join(format_param_value(v, where) for v in value) + "]"
    raise ConfigError(f"{where}: unsupported parameter value {value!r} ({type(value).__name__})")


# --- reading -----------------------------------------------------------------------------------
@dataclass
class _Scope:
    ctx: SubstitutionContext
    namespace: str = ""
    env: dict[str, str] = field(default_factory=dict)
    unset_env: list[str] = field(default_factory=list)
    global_params: list[tuple[str, str]] = field(default_factory=list)

    def child(self, filename: Path | None = None, scoped: bool = True) -> _Scope:
        return _Scope(
            ctx=self.ctx.child(filename, scoped=scoped),
            namespace=self.namespace,
            env=dict(self.env) if scoped else self.env,
            unset_env=list(self.unset_env) if scoped else self.unset_env,
            global_params=list(self.global_params) if scoped else self.global_params,
        )


def _join_ns(base: str, ns: str) -> str:
    ns = ns.strip()
    if not ns:
        return base
    if ns.startswith("/"):
        out = ns
    else:
        out = base.rstrip("/") + "/" + ns
    out = "/" + "/".join(p for p in out.split("/") if p)
    return out


class _Loader:
    def __init__(self, environ: dict[str, str] | None, find_prefix) -> None:  # noqa: ANN001
        self.environ = environ
        self.find_prefix = find_prefix
        self.processes: list[NodeProcess] = []
        self.declared: dict[str, LaunchArg] = {}
        self.warnings: list[str] = []
        self.stack: list[Path] = []
        self.current_file: Path | None = None

    # helpers
    def sub(self, value: Any, scope: _Scope, where: str, strict: bool = True) -> str:
        """Substitute a string attribute. ``ros2 launch`` (launch_yaml) accepts only strings
        for these; a YAML number or bool is converted here but noted in the plan's warnings."""
        if value is None:
            raise ConfigError(f"{where}: missing value")
        if isinstance(value, (dict, list)):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__}")
        if strict and isinstance(value, (bool, int, float)) and self.current_file is not None \
                and self.current_file.suffix != ".xml":
            text = ("true" if value else "false") if isinstance(value, bool) else str(value)
            note = f"{where}: ros2 launch needs a string here, write \"{text}\" (got YAML {type(value).__name__} {value!r})"
            if note not in self.warnings:
                self.warnings.append(note)
        if isinstance(value, bool):
            return "true" if value else "false"
        return substitute(str(value), scope.ctx)

    def read_file(self, path: Path) -> list:
        path = path.resolve()
        if not path.is_file():
            raise ConfigError(f"launch file {path} does not exist")
        if path in self.stack:
            raise ConfigError(f"launch file {path} includes itself (via {' -> '.join(p.name for p in self.stack)})")
        if path.suffix == ".xml":
            from workcell.launch.xml_format import read_xml_entities

            return read_xml_entities(path)
        if path.suffix == ".py":
            raise ConfigError(f"{path.name}: Python launch files need ros2launch; use the YAML (or XML) format")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            at = f":{mark.line + 1}" if mark is not None else ""
            raise ConfigError(f"{path}{at}: not valid YAML ({getattr(exc, 'problem', exc)})") from None
        if not isinstance(data, dict) or "launch" not in data:
            raise ConfigError(f"{path}: a YAML launch file needs a top-level 'launch:' list")
        entities = data["launch"] or []
        if not isinstance(entities, list):
            raise ConfigError(f"{path}: 'launch:' must be a list of entities")
        return entities

    def load(self, path: Path, scope: _Scope) -> None:
        entities = self.read_file(path)
        self.stack.append(path.resolve())
        outer, self.current_file = self.current_file, path
        try:
            self.entities(entities, scope, path)
        finally:
            self.stack.pop()
            self.current_file = outer

    def entities(self, entities: list, scope: _Scope, path: Path) -> None:
        for i, ent in enumerate(entities):
            where = f"{path.name}: entity {i + 1}"
            if not isinstance(ent, dict) or len(ent) != 1:
                raise ConfigError(f"{where}: each entity is a one-key mapping like '- node: {{...}}', got {ent!r}")
            kind, body = next(iter(ent.items()))
            body = {} if body is None else body
            if not isinstance(body, dict):
                raise ConfigError(f"{where} ({kind}): expected a mapping of attributes")
            where = f"{path.name}: {kind} {body.get('name', body.get('exec', '')) or i + 1}"
            for cond in ("if", "unless"):
                if cond in body and not isinstance(body[cond], str):
                    self.sub(body[cond], scope, f"{where} {cond}")  # notes the upstream string rule
            if not evaluate_condition(body, scope.ctx, where):
                continue
            handler = getattr(self, "e_" + kind.replace("-", "_"), None)
            if handler is None:
                raise ConfigError(f"{where}: unsupported launch entity {kind!r}")
            handler(body, scope, path, where)

    # entities
    def e_arg(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        name = str(body.get("name") or "")
        if not name:
            raise ConfigError(f"{where}: arg needs a name")
        default = body.get("default")
        default_s = None if default is None else self.sub(default, scope, f"{where} default")
        self.declared.setdefault(name, LaunchArg(name, default_s, str(body.get("description", "")), str(path)))
        if name not in scope.ctx.variables:
            if default_s is None:
                raise ConfigError(f"launch argument {name!r} is required ({path.name}): pass {name}:=<value>")
            scope.ctx.variables[name] = default_s

    def e_let(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        name = str(body.get("name") or "")
        if not name or "value" not in body:
            raise ConfigError(f"{where}: let needs name and value")
        scope.ctx.variables[name] = self.sub(body["value"], scope, where)

    def e_set_env(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        scope.env[self.sub(body.get("name"), scope, where)] = self.sub(body.get("value"), scope, where)

    def e_unset_env(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        name = self.sub(body.get("name"), scope, where)
        scope.env.pop(name, None)
        scope.unset_env.append(name)

    def e_push_ros_namespace(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        scope.namespace = _join_ns(scope.namespace, self.sub(body.get("namespace"), scope, where))

    def e_set_parameter(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        name = self.sub(body.get("name"), scope, where)
        if not isinstance(body.get("value"), str):
            self.sub(body.get("value"), scope, f"{where} value")  # notes the upstream string rule
        scope.global_params.append((name, self.param_value(body.get("value"), scope, f"{where} {name}")))

    def e_group(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        scoped = str(body.get("scoped", True)).lower() not in ("false", "0")
        inner = scope.child(scoped=scoped)
        if "namespace" in body:  # shorthand accepted by some launch versions
            inner.namespace = _join_ns(inner.namespace, self.sub(body["namespace"], scope, where))
        children = body.get("children") or []
        if not isinstance(children, list):
            raise ConfigError(f"{where}: group children must be a list")
        self.entities(children, inner, path)

    def e_include(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        target = Path(self.sub(body.get("file"), scope, f"{where} file"))
        if not target.is_absolute():
            target = path.parent / target
        if not target.name.endswith((".yaml", ".yml", ".xml")):
            raise ConfigError(f"{where}: only YAML or XML launch files can be included here, not {target.name}")
        inner = scope.child(filename=target.resolve(), scoped=True)
        for a in body.get("arg") or []:
            if not isinstance(a, dict) or "name" not in a or "value" not in a:
                raise ConfigError(f"{where}: include args need name and value, got {a!r}")
            inner.ctx.variables[str(a["name"])] = self.sub(a["value"], scope, f"{where} arg {a['name']}")
        self.load(target, inner)

    def param_value(self, value: Any, scope: _Scope, where: str) -> str:
        if isinstance(value, str):
            value = _typed(self.sub(value, scope, where))
        elif isinstance(value, list):
            value = [_typed(self.sub(v, scope, where)) if isinstance(v, str) else v for v in value]
        return format_param_value(value, where)

    def params(self, entries: Any, scope: _Scope, where: str, prefix: str = "") -> list[tuple[str, ...]]:
        if entries is None:
            return []
        if not isinstance(entries, list):
            raise ConfigError(f"{where}: 'param' must be a list")
        out: list[tuple[str, ...]] = []
        for p in entries:
            if not isinstance(p, dict):
                raise ConfigError(f"{where}: bad param entry {p!r}")
            if "from" in p:
                f = Path(self.sub(p["from"], scope, f"{where} param from"))
                if not f.is_file():
                    raise ConfigError(f"{where}: parameter file {f} does not exist")
                try:
                    content = yaml.safe_load(f.read_text())
                except yaml.YAMLError as exc:
                    raise ConfigError(f"{where}: parameter file {f} is not valid YAML ({exc})") from None
                if not isinstance(content, dict) or "ros__parameters" not in json.dumps(content):
                    raise ConfigError(f"{where}: {f} is not a ROS 2 parameter file (<node>: ros__parameters: ...)")
                out.append(("file", str(f.resolve())))
                continue
            name = self.sub(p.get("name"), scope, f"{where} param name")
            full = f"{prefix}{name}"
            if "param" in p:
                out += self.params(p["param"], scope, where, prefix=full + ".")
            elif "value" in p:
                out.append(("value", full, self.param_value(p["value"], scope, f"{where} param {full}")))
            else:
                raise ConfigError(f"{where}: param {full!r} needs a value, a nested param list or from:")
        return out

    def e_node(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        known = {"pkg", "exec", "name", "namespace", "param", "remap", "args", "ros_args", "output", "env",
                 "launch-prefix", "on_exit", "respawn", "respawn_delay", "exec_name", "if", "unless"}
        for k in body:
            if k not in known:
                raise ConfigError(f"{where}: unknown node attribute {k!r} (known: {', '.join(sorted(known))})")
        pkg = self.sub(body.get("pkg"), scope, f"{where} pkg")
        exe = self.sub(body.get("exec"), scope, f"{where} exec")
        name = self.sub(body["name"], scope, where) if "name" in body else ""
        ns = _join_ns(scope.namespace, self.sub(body["namespace"], scope, where)) if "namespace" in body else scope.namespace
        remaps = []
        for r in body.get("remap") or []:
            if not isinstance(r, dict) or "from" not in r or "to" not in r:
                raise ConfigError(f"{where}: remap entries need from and to, got {r!r}")
            remaps.append((self.sub(r["from"], scope, where), self.sub(r["to"], scope, where)))
        proc = NodeProcess(
            package=pkg,
            executable=exe,
            name=name,
            namespace=ns,
            ros_params=[("value", n, v) for n, v in scope.global_params] + self.params(body.get("param"), scope, where),
            remaps=remaps,
            args=shlex.split(self.sub(body["args"], scope, where)) if "args" in body else [],
            ros_args=shlex.split(self.sub(body["ros_args"], scope, where)) if "ros_args" in body else [],
            env={**scope.env, **self.env_list(body.get("env"), scope, where)},
            unset_env=list(scope.unset_env),
            launch_prefix=shlex.split(self.sub(body["launch-prefix"], scope, where)) if "launch-prefix" in body else [],
            output=self.sub(body.get("output", "screen"), scope, where),
            on_exit=self.on_exit(body, scope, where),
            source=str(path),
            **self.respawn(body, scope, where),
        )
        label = self.sub(body["exec_name"], scope, where) if "exec_name" in body else (name or exe)
        proc.label = (ns.strip("/") + "/" if ns.strip("/") else "") + label
        self.processes.append(proc)

    def e_executable(self, body: dict, scope: _Scope, path: Path, where: str) -> None:
        cmd = shlex.split(self.sub(body.get("cmd"), scope, f"{where} cmd"))
        if not cmd:
            raise ConfigError(f"{where}: executable needs a cmd")
        if "args" in body:
            cmd += shlex.split(self.sub(body["args"], scope, where))
        name = self.sub(body["name"], scope, where) if "name" in body else Path(cmd[0]).name
        self.processes.append(
            NodeProcess(package=None, executable=cmd[0], name="", cmd=cmd, label=name,
                        env={**scope.env, **self.env_list(body.get("env"), scope, where)},
                        unset_env=list(scope.unset_env),
                        launch_prefix=shlex.split(self.sub(body["launch-prefix"], scope, where)) if "launch-prefix" in body else [],
                        output=self.sub(body.get("output", "screen"), scope, where),
                        on_exit=self.on_exit(body, scope, where), source=str(path), **self.respawn(body, scope, where))
        )

    def env_list(self, entries: Any, scope: _Scope, where: str) -> dict[str, str]:
        out = {}
        for e in entries or []:
            if not isinstance(e, dict) or "name" not in e or "value" not in e:
                raise ConfigError(f"{where}: env entries need name and value, got {e!r}")
            out[self.sub(e["name"], scope, where)] = self.sub(e["value"], scope, where)
        return out

    def respawn(self, body: dict, scope: _Scope, where: str) -> dict[str, Any]:
        on = self.sub(body.get("respawn", "false"), scope, f"{where} respawn").strip().lower() in ("true", "1", "yes")
        try:
            delay = float(self.sub(body.get("respawn_delay", 0.0), scope, where, strict=False))
        except ValueError:
            raise ConfigError(f"{where}: respawn_delay must be a number of seconds") from None
        if delay < 0:
            raise ConfigError(f"{where}: respawn_delay must be >= 0")
        return {"respawn": on, "respawn_delay_s": delay}

    def on_exit(self, body: dict, scope: _Scope, where: str) -> str:
        if "on_exit" not in body:
            return ""
        v = body["on_exit"]
        text = self.sub(v, scope, where) if not isinstance(v, list) else "shutdown" if any(
            isinstance(x, dict) and "shutdown" in x for x in v) else ""
        if text not in ("", "shutdown"):
            raise ConfigError(f"{where}: on_exit supports only 'shutdown', got {text!r}")
        return text


def parse_cli_args(items: list[str]) -> dict[str, str]:
    """``name:=value`` items -> dict; ConfigError on anything else."""
    out = {}
    for item in items:
        if ":=" not in item:
            raise ConfigError(f"launch arguments are given as name:=value, got {item!r}")
        k, v = item.split(":=", 1)
        if not k:
            raise ConfigError(f"launch argument {item!r} has no name")
        out[k] = v
    return out


def load_launch(
    path: str | Path,
    args: dict[str, str] | None = None,
    environ: dict[str, str] | None = None,
    find_prefix=None,  # noqa: ANN001 - Callable[[str], str] | None
) -> LaunchPlan:
    """Read ``path`` with launch arguments ``args`` -> LaunchPlan. ConfigError on any problem."""
    import os

    path = Path(path).resolve()
    args = dict(args or {})
    loader = _Loader(environ, find_prefix)
    ctx = SubstitutionContext(variables=dict(args), filename=path, environ=os.environ if environ is None else environ,
                              find_prefix=find_prefix)
    scope = _Scope(ctx=ctx)
    loader.load(path, scope)
    undeclared = sorted(set(args) - set(loader.declared))
    if undeclared:
        loader.warnings.append(f"launch arguments not declared by any file: {', '.join(undeclared)}")
    # unique log labels
    seen: dict[str, int] = {}
    for p in loader.processes:
        n = seen.get(p.label, 0)
        seen[p.label] = n + 1
        if n:
            p.label = f"{p.label}-{n + 1}"
    return LaunchPlan(path, loader.processes, loader.declared, dict(ctx.variables), loader.warnings)
