# DreamUp3D's inference options (the box search after the shape completion) on the validation scenes:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/dreamup3d.yaml
pipeline: dreamup3d
data: data/tabletop
split: val
description: >
  One inference option at a time around the shipped checkpoint (models/dreamup3d_cpu, weights unchanged): the
  completion grid at inference (voxels_infer; training uses 8^3 voxels jittered inside their cells), the
  shape-GRAF occupancy that makes a voxel part of the completion (occupancy_threshold), how far from the observed
  points a completion voxel may lie (completion_max_dist_m, 0 = anywhere), the shape completions per slot
  (completion_seeds), where the box rotation comes from (box_rotation_from), the footprint on the table
  (box_on_table), the minimum-volume tolerance (box_beta) and the local rotation refinement (box_refine_steps).
  The shipped model infers with voxels_infer 12, occupancy_threshold 0.8, completion_max_dist_m 0.05,
  completion_seeds 2, box_rotation_from observed, box_on_table true, box_beta 0.01 and box_refine_steps 4.
  Segmentation does not depend on these options.
columns:
  box IoU acc@0.3: pose.acc@0.3
  box IoU acc@0.5: pose.acc@0.5
  box IoU acc@0.7: pose.acc@0.7
  mean box IoU: pose.mean_iou
  rotation error median (deg): pose.rotation_error_deg.median
  rotation error mean (deg): pose.rotation_error_deg.mean
  centre error median (m): pose.translation_error_m.median
candidates:
  - name: shipped
    options: {}
  - name: voxels 8
    options: {voxels_infer: 8}
  - name: voxels 16
    options: {voxels_infer: 16}
  - name: the training's grid and threshold
    options: {voxels_infer: 8, occupancy_threshold: 0.5}
  - name: occupancy 0.5
    options: {occupancy_threshold: 0.5}
  - name: occupancy 0.7
    options: {occupancy_threshold: 0.7}
  - name: occupancy 0.9
    options: {occupancy_threshold: 0.9}
  - name: completion within 3 cm
    options: {completion_max_dist_m: 0.03}
  - name: completion within 4 cm
    options: {completion_max_dist_m: 0.04}
  - name: completion anywhere
    options: {completion_max_dist_m: 0.0}
  - name: one completion seed
    options: {completion_seeds: 1}
  - name: three completion seeds
    options: {completion_seeds: 3}
  - name: rotation from all points
    options: {box_rotation_from: all}
  - name: no table footprint
    options: {box_on_table: false}
  - name: beta 0
    options: {box_beta: 0.0}
  - name: beta 0.05
    options: {box_beta: 0.05}
  - name: no rotation refinement
    options: {box_refine_steps: 0}
