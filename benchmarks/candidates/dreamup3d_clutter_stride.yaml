# The pixel grid a 640x480 clutter frame is read on (the model's input resolution), on the validation scenes:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/dreamup3d_clutter_stride.yaml \
#       --option checkpoint=models/dreamup3d_clutter_cpu/training/best/model.pt --limit 20
pipeline: dreamup3d
data: data/clutter
split: val
description: >
  Every pixel_stride-th pixel of the 640x480 frame is deprojected (the RANSAC table, the foreground candidates
  and the labelled pixel grid of the output mask all live on that grid): 4 = 160x120 (the clutter_cpu preset,
  trained on it), 3 = 213x160, 2 = 320x240 (the cpu preset's). The same clutter_cpu weights for each row.
columns:
  ARI-FG: segmentation.ari_fg.mean
  MSC-FG: segmentation.msc_fg.mean
  box IoU acc@0.5: pose.acc@0.5
  box IoU acc@0.7: pose.acc@0.7
candidates:
  - name: 160x120 (stride 4)
    options: {pixel_stride: 4}
  - name: 213x160 (stride 3)
    options: {pixel_stride: 3}
  - name: 320x240 (stride 2)
    options: {pixel_stride: 2}
