"""The interfaces built from source import and have the upstream fields."""

from __future__ import annotations


def test_interfaces_import_with_upstream_fields() -> None:
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import BoundingBox3D, Detection3D, Detection3DArray, LabelInfo, VisionClass
    from workcell_msgs.action import PickPlace
    from workcell_msgs.msg import ObjectLatents
    from workcell_msgs.srv import ResetScene

    assert list(Detection3DArray.get_fields_and_field_types()) == ["header", "detections"]
    assert list(Detection3D.get_fields_and_field_types()) == ["header", "results", "bbox", "id"]
    assert list(BoundingBox3D.get_fields_and_field_types()) == ["center", "size"]
    assert list(LabelInfo.get_fields_and_field_types()) == ["header", "class_map", "threshold"]
    assert VisionClass.get_fields_and_field_types() == {"class_id": "uint16", "class_name": "string"}
    assert TFMessage.get_fields_and_field_types() == {"transforms": "sequence<geometry_msgs/TransformStamped>"}
    assert ObjectLatents.get_fields_and_field_types() == {
        "header": "std_msgs/Header",
        "ids": "sequence<string>",
        "dim": "uint32",
        "data": "sequence<float>",
    }
    assert "success" in PickPlace.Result.get_fields_and_field_types()
    assert "seed" in ResetScene.Request.get_fields_and_field_types()


def test_cli_help_lists_every_command() -> None:
    import subprocess
    import sys
    from pathlib import Path

    from workcell.cli.main import COMMANDS

    exe = Path(sys.executable).parent / "workcell"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for name in COMMANDS:
        assert f"  {name}" in out.stdout
