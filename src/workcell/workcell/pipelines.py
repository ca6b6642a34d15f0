"""Registry of perception pipelines, by name.

A pipeline turns RGBDFrames into SceneEstimates. It is what `workcell replay --through`,
`workcell evaluate --pred`, the benchmarks and the nodes run. Entries are imported lazily
so that, say, the geometric baseline works without torch being imported.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

from workcell.errors import ConfigError
from workcell.records import RGBDFrame, SceneEstimate


class Pipeline(Protocol):
    """What every perception pipeline offers."""

    name: str

    def process(self, frame: RGBDFrame) -> SceneEstimate:
        """Perceive one frame. Raises workcell.errors.InputError on unusable input."""
        ...

    def reset(self) -> None:
        """Forget temporal state (object ids, recurrent state): a new scene starts."""
        ...


# name -> "module:factory"; factory(**options) -> Pipeline
PIPELINES: dict[str, str] = {
    "geometric": "workcell.baseline.geometric:GeometricPipeline",
    "dreamup3d": "dreamup3d_perception.pipeline:make_dreamup3d",
    "obpose": "dreamup3d_perception.pipeline:make_obpose",
    "apex": "apex_tracker.pipeline:make_apex",
    "depth_threshold": "workcell.testing_pipelines:make_depth_threshold",  # deterministic test fixture
}


# name -> the options under which the pipeline's boxes are the thesis's own pose: the minimum-volume
# box of the object's observed (and, for DreamUp3D, completed) points, with no footprint rule and the
# rotation from all points. `workcell evaluate` scores these boxes beside the pipeline's own.
THESIS_BOX_OPTIONS: dict[str, dict[str, Any]] = {
    "dreamup3d": {"box_on_table": False, "box_rotation_from": "all"},
    "obpose": {"box_on_table": False, "box_rotation_from": "all"},
}


def make_pipeline(name: str, **options: Any) -> Pipeline:
    """Build a registered pipeline by name."""
    if name not in PIPELINES:
        raise ConfigError(f"unknown pipeline {name!r}; known: {', '.join(sorted(PIPELINES))}")
    module_name, _, attr = PIPELINES[name].partition(":")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ModuleNotFoundError, AttributeError) as exc:
        raise ConfigError(f"pipeline {name!r} is not available: {exc}") from exc
    return factory(**options)
