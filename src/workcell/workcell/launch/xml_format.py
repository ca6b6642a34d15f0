"""ROS 2's XML launch format (``*.launch.xml``) -> the entity lists the YAML loader reads.

The XML frontend of launch / launch_ros describes the same entities as the YAML one, as
elements with attributes; children of ``node`` (``param``, ``remap``, ``env``) and of
``include`` (``arg``) become the lists YAML uses, children of ``group`` become its
``children``. ``<param name="p" value="a,b" value-sep=","/>`` gives a list value.

    <launch>
      <arg name="rate" default="10.0" description="publish rate"/>
      <node pkg="workcell" exec="probe_talker" name="talker" namespace="/probe">
        <param from="$(dirname)/../config/probe.yaml"/>
        <param name="rate_hz" value="$(var rate)"/>
        <remap from="image" to="camera/image_raw"/>
      </node>
      <group><push-ros-namespace namespace="sim"/> ... </group>
    </launch>
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from workcell.errors import ConfigError

_NODE_LISTS = {"param": "param", "remap": "remap", "env": "env"}


def _param(el: ET.Element, where: str) -> dict[str, Any]:
    out: dict[str, Any] = dict(el.attrib)
    children = [c for c in el if c.tag == "param"]
    if children:
        out["param"] = [_param(c, where) for c in children]
    sep = out.pop("value-sep", None)
    if sep is not None and "value" in out:
        out["value"] = [v for v in str(out["value"]).split(sep)]
    return out


def _entity(el: ET.Element, where: str) -> dict[str, Any]:
    attrs: dict[str, Any] = dict(el.attrib)
    tag = el.tag
    if tag in ("node", "executable"):
        for child in el:
            key = _NODE_LISTS.get(child.tag)
            if key is None:
                raise ConfigError(f"{where}: <{tag}> cannot contain <{child.tag}>")
            attrs.setdefault(key, []).append(_param(child, where) if key == "param" else dict(child.attrib))
    elif tag == "include":
        for child in el:
            if child.tag != "arg":
                raise ConfigError(f"{where}: <include> can only contain <arg>, not <{child.tag}>")
            attrs.setdefault("arg", []).append(dict(child.attrib))
    elif tag == "group":
        attrs["children"] = [_entity(c, where) for c in el]
    elif len(el):
        raise ConfigError(f"{where}: <{tag}> takes no child elements")
    return {tag: attrs}


def read_xml_entities(path: Path) -> list[dict[str, Any]]:
    """The entity list of an XML launch file (ConfigError on malformed XML or a wrong root)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{path}:{exc.position[0]}: not valid XML ({exc})") from None
    if root.tag != "launch":
        raise ConfigError(f"{path}: an XML launch file has a <launch> root element, not <{root.tag}>")
    return [_entity(el, path.name) for el in root]
