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
        (bool, False): T.BOOL,
        (int, False): T.INTEGER,
        (float, False): T.DOUBLE,
        (str, False): T.STRING,
        (bool, True): T.BOOL_ARRAY,
        (int, True): T.INTEGER_ARRAY,
        (float, True): T.DOUBLE_ARRAY,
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
        if is_list != isinstance(value, (list, tuple)) or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in items
        ):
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
            values[f.name] = declare_config(
                node,
                type(default),
                {k[len(f.name) + 1 :]: v for k, v in descriptions.items() if k.startswith(f.name + ".")},
                prefix=name + ".",
                read_only=read_only,
            )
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


def ranged(
    description: str, lo: float | None = None, hi: float | None = None, step: float | None = None, **fields: Any
):  # noqa: ANN201 - rcl_interfaces ParameterDescriptor
    """A ParameterDescriptor whose value must lie in [lo, hi]: an IntegerRange when both bounds are ints, else a
    FloatingPointRange. rclpy then refuses a value outside it, at start and in set_parameters, with a reason
    naming the range. ``fields``: other descriptor fields (read_only, dynamic_typing, additional_constraints)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    desc = ParameterDescriptor(description=description, **fields)
    if lo is None or hi is None:
        return desc
    if isinstance(lo, int) and isinstance(hi, int) and not isinstance(lo, bool):
        desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=int(step or 1))]
    else:
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step or 0.0))
        ]
    lo_s, hi_s = (f"{v:g}" for v in (lo, hi))
    desc.additional_constraints = (
        desc.additional_constraints + "; " if desc.additional_constraints else ""
    ) + f"in [{lo_s}, {hi_s}]"
    return desc


def declare_ranged(
    node,
    name: str,
    default: Any,
    description: str,
    lo: float | None = None,  # noqa: ANN001
    hi: float | None = None,
    **fields: Any,
) -> Any:
    """Declare one parameter with ``ranged(...)``; a start value outside the range or of the wrong type raises
    ConfigError naming the parameter (spin_node prints it and exits 1). An integer given for a float parameter
    is accepted (the descriptor then allows dynamic typing; ``check_values`` keeps refusing non-numbers and
    values outside the range at run time). Returns the value."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    desc = ranged(description, lo, hi, **fields)
    try:
        value = node.declare_parameter(name, default, desc).value
    except InvalidParameterTypeException as exc:
        if not isinstance(default, float):
            raise ConfigError(f"parameter {name!r}: {exc}") from None
        desc.dynamic_typing = True
        value = node.declare_parameter(name, default, desc).value
    except InvalidParameterValueException as exc:
        raise ConfigError(f"parameter {name!r}: {exc}") from None
    reason = _value_problem(desc, value)
    if reason:
        raise ConfigError(f"parameter {name!r}: {reason}")
    return float(value) if isinstance(default, float) else value


def _value_problem(desc, value: Any) -> str:  # noqa: ANN001 - rcl_interfaces ParameterDescriptor
    """Why ``value`` does not fit the numeric range of ``desc`` ('' when it does or there is none)."""
    ranges = list(desc.floating_point_range) + list(desc.integer_range)
    if not ranges:
        return ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"must be a number, got {value!r}"
    r = ranges[0]
    if not r.from_value <= value <= r.to_value:
        return f"{value!r} is outside [{r.from_value:g}, {r.to_value:g}]"
    return ""


def check_values(node, params) -> str:  # noqa: ANN001 - rclpy Node, list of rclpy Parameter
    """For an on-set-parameters callback: why one of ``params`` does not fit its descriptor's range ('' when all
    do). rclpy checks the ranges itself for values of the declared type; this also covers the integer given to a
    float parameter declared with dynamic typing."""
    for p in params:
        if not node.has_parameter(p.name):
            continue
        problem = _value_problem(node.describe_parameter(p.name), p.value)
        if problem:
            return f"{p.name}: {problem}"
    return ""
