# The box rule after DreamUp3D's shape completion, on the validation scenes:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/dreamup3d_box_rule.yaml
pipeline: dreamup3d
data: data/tabletop
split: val
description: >
  The thesis's pose is the minimum-volume box of the object's observed and completed points. Two rules may be
  added after the model: the footprint rule (box_on_table: the box cloud's projection onto the table plane joins
  it, since objects rest on the table) and the rotation source (box_rotation_from observed: the rotation comes
  from the observed points, the extents from all points, since the completion voxels lie on a lattice aligned with
  the table axes). Each combination is scored on the validation split with the shipped checkpoint. The shipped
  configuration keeps both rules: the footprint lifts acc@0.5 by about 0.19 on val, and with it the rotation from
  the observed points gives the same mean box IoU as the rotation from all points, a higher acc@0.7 and a rotation
  error several times smaller, for an acc@0.5 0.014 lower.
columns:
  box IoU acc@0.3: pose.acc@0.3
  box IoU acc@0.5: pose.acc@0.5
  box IoU acc@0.7: pose.acc@0.7
  mean box IoU: pose.mean_iou
  rotation error median (deg): pose.rotation_error_deg.median
  rotation error mean (deg): pose.rotation_error_deg.mean
  centre error median (m): pose.translation_error_m.median
candidates:
  - name: thesis box (no footprint, rotation from all points)
    options: {box_on_table: false, box_rotation_from: all}
  - name: footprint, rotation from all points
    options: {box_on_table: true, box_rotation_from: all}
  - name: no footprint, rotation from the observed points
    options: {box_on_table: false, box_rotation_from: observed}
  - name: footprint, rotation from the observed points
    options: {box_on_table: true, box_rotation_from: observed}
