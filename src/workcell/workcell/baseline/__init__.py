"""Classical baselines to compare the learned models against (never the product's perception)."""

from workcell.baseline.geometric import GeometricConfig, GeometricPipeline

__all__ = ["GeometricConfig", "GeometricPipeline"]
