# The box search's rotation grid against its local refinement, on the validation scenes (the search itself has
# no weights, so the shipped checkpoint scores it for every preset):
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/dreamup3d_box_search.yaml
pipeline: dreamup3d
data: data/tabletop
split: val
description: >
  The HEALPix SO(3) grid of the minimum-volume box search at inference (so3_level_infer: 2 = 4,608 rotations,
  1 = 576) and the rounds of local refinement around the chosen rotation (box_refine_steps, 27 rotations per
  round, the step halved each round), around the shipped checkpoint (models/dreamup3d_cpu, weights unchanged).
  A clutter scene has up to 12 objects, each searched twice (the rotation from the observed points, the
  extents from every point), so the grid is most of the clutter preset's network time.
columns:
  box IoU acc@0.3: pose.acc@0.3
  box IoU acc@0.5: pose.acc@0.5
  box IoU acc@0.7: pose.acc@0.7
  mean box IoU: pose.mean_iou
  rotation error median (deg): pose.rotation_error_deg.median
  centre error median (m): pose.translation_error_m.median
candidates:
  - name: shipped (level 2, 4 rounds)
    options: {}
  - name: level 1, 4 rounds
    options: {so3_level_infer: 1}
  - name: level 1, 6 rounds
    options: {so3_level_infer: 1, box_refine_steps: 6}
