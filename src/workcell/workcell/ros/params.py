"""A component's @dataclass config <-> the ROS parameters of its node.

    @dataclass
    class TrackerConfig:
        checkpoint: str = ""
        threads: int = 1
        rate_hz: float = 10.0
        topics: list[str] = field(default_factory=list)
        def validate(self) -> None: ...          # optional, raises ConfigError

    cfg = declare_config(node, TrackerConfig, {"threads": "torch threads", ...})

- one ROS parameter per field (nested dataclasses become ``outer.inner``), typed from the
  field's default or annotation (bool, int, float, str and lists of them; tuples too),
  with its description (from ``descriptions``, else the field's ``metadata["help"]``) and
  read-only (changing it at run time is refused by rclpy) unless ``read_only=False``;
- an integer given for a float field (``rate_hz:=5``) is accepted, as users expect;
- a wrong type or a value the config's ``validate()`` rejects raises ConfigError with one
  line naming the parameter (spin_node prints it and exits 1, no traceback).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any

from workcell.errors import ConfigError

_SCALARS = (bool, int, float, str)


def _kind_of(default: Any, hint: Any) -> tuple[type, bool]:
    """(element type, is_list) of a field from its default or its type hint."""
    origin = typing.get_origin(hint)
    if isinstance(default, (list, tuple)) or origin in (list, tuple):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        if args and args[0] in _SCALARS:
            return args[0], True
        if default:
            return type(default[0]), True
        raise ConfigError(f"cannot tell the element type of list parameter with default {default!r} ({hint})")
    if isinstance(default, _SCALARS):
        return type(default), False
    if hint in _SCALARS:
        return hint, False
    raise ConfigError(f"unsupported parameter type {hint!r} (default {default!r})")


def _ros_type(kind: type, is_list: bool):  # noqa: ANN202
    from rclpy.parameter import Parameter

    T = Parameter.Type  # noqa: N806

    return {
        (bool, False): T.BOOL, (int, False): T.INTEGER, (float, False): T.DOUBLE, (str, False): T.STRING,
        (bool, True): T.BOOL_ARRAY, (int, True): T.INTEGER_ARRAY, (float, True): T.DOUBLE_ARRAY,
        (str, True): T.STRING_ARRAY,
    }[(kind, is_list)]


def _kind_name(kind: type, is_list: bool) -> str:
    base = {bool: "a bool", int: "an integer", float: "a number", str: "a string"}[kind]
    return f"a list of {base.split(' ', 1)[1]}s" if is_list else base


def _declare_one(node, name: str, default: Any, kind: type, is_list: bool, description: str, read_only: bool) -> Any:  # noqa: ANN001
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    desc = ParameterDescriptor(description=description, read_only=read_only)
    try:
        if is_list and not default:
            value = node.declare_parameter(name, _ros_type(kind, True), desc).value
        else:
            value = node.declare_parameter(name, list(default) if is_list else default, desc).value
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        if kind is not float:
            raise ConfigError(f"parameter {name!r} must be {_kind_name(kind, is_list)} ({exc})") from None
        # an integer for a float parameter: accept it
        desc.dynamic_typing = True
        value = node.declare_parameter(name, list(default) if is_list else default, desc).value
        items = value if is_list and isinstance(value, (list, tuple)) else [value]
        if is_list != isinstance(value, (list, tuple)) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in items):
            raise ConfigError(f"parameter {name!r} must be {_kind_name(kind, is_list)}, got {value!r}") from None
        value = [float(v) for v in value] if is_list else float(value)
    if value is None and is_list:
        value = []
    return value


def declare_config(
    node,  # noqa: ANN001 - rclpy Node
    cfg_cls: type,
    descriptions: Mapping[str, str] | None = None,
    prefix: str = "",
    read_only: bool = True,
    exclude: tuple[str, ...] = (),
) -> Any:
    """Declare one ROS parameter per field of the dataclass ``cfg_cls``; return the filled config."""
    if not dataclasses.is_dataclass(cfg_cls):
        raise TypeError(f"{cfg_cls!r} is not a dataclass")
    descriptions = dict(descriptions or {})
    hints = typing.get_type_hints(cfg_cls)
    defaults = cfg_cls()
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cfg_cls):
        if not f.init or f.name.startswith("_") or f.name in exclude:
            continue
        name = prefix + f.name
        default = getattr(defaults, f.name)
        hint = hints.get(f.name)
        if dataclasses.is_dataclass(default):
            values[f.name] = declare_config(node, type(default), {k[len(f.name) + 1:]: v for k, v in descriptions.items()
                                                                   if k.startswith(f.name + ".")},
                                            prefix=name + ".", read_only=read_only)
            continue
        kind, is_list = _kind_of(default, hint)
        help_ = descriptions.get(f.name) or str(f.metadata.get("help", ""))
        value = _declare_one(node, name, default, kind, is_list, help_, read_only)
        if is_list and isinstance(default, tuple):
            value = tuple(value)
        values[f.name] = value
    try:
        cfg = cfg_cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"parameters of {cfg_cls.__name__}: {exc}") from None
    validate = getattr(cfg, "validate", None)
    if callable(validate):
        try:
            validate()
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"parameters of {cfg_cls.__name__}: {exc}") from None
    return cfg
