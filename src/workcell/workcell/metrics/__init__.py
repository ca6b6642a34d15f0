"""Metrics of the thesis, as its reference code computes them (pure numpy/scipy/sklearn/motmetrics).

segmentation: ARI, ARI-FG, MSC, MSC-FG, background IoU   (thesis Tables 4.1, 5.2)
tracking:     mask-based MOT16 metrics via motmetrics     (thesis Table 4.2)
boxes:        exact oriented 3D box IoU, pose accuracy, symmetry-aware rotation error (Table 6.3)
reconstruction: ground-truth-to-reconstruction distance, mean ("DHD") and max (Table 6.1)
matching:     object matching accuracy from latents       (Table 6.2)
rearrangement: final distance to goal with the 1 m off-table penalty (Table 4.4)
"""

from workcell.metrics.boxes import (
    POSE_IOU_THRESHOLDS,
    Box3D,
    box_iou,
    intersection_volume,
    match_boxes,
    pose_accuracy,
    rotation_error,
    symmetric_box_iou,
)
from workcell.metrics.matching import latent_distances, match_objects, matching_accuracy
from workcell.metrics.rearrangement import OFF_TABLE_PENALTY_M, TableExtent, rearrangement_errors
from workcell.metrics.reconstruction import ReconstructionScores, gt_to_recon_distances, reconstruction_scores
from workcell.metrics.segmentation import (
    SegmentationScores,
    ari,
    ari_fg,
    background_iou,
    mean_scores,
    msc,
    segmentation_scores,
    to_labels,
)
from workcell.metrics.tracking import MOTEvaluator, MOTScores, mask_iou_matrix, masks_from_labels, mot_scores

__all__ = [
    "POSE_IOU_THRESHOLDS",
    "Box3D",
    "box_iou",
    "intersection_volume",
    "match_boxes",
    "pose_accuracy",
    "rotation_error",
    "symmetric_box_iou",
    "latent_distances",
    "match_objects",
    "matching_accuracy",
    "OFF_TABLE_PENALTY_M",
    "TableExtent",
    "rearrangement_errors",
    "ReconstructionScores",
    "gt_to_recon_distances",
    "reconstruction_scores",
    "SegmentationScores",
    "ari",
    "ari_fg",
    "background_iou",
    "mean_scores",
    "msc",
    "segmentation_scores",
    "to_labels",
    "MOTEvaluator",
    "MOTScores",
    "mask_iou_matrix",
    "masks_from_labels",
    "mot_scores",
]
