# How far apart in colour touching APEX segments may be and still be published as one (merge_colour), on the
# validation videos:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/apex_merge.yaml
pipeline: apex
data: data/pushing
split: val
description: >
  The colour merge of the shipped read (models/apex_cpu): touching segments (at least merge_min_border 4 shared
  pixel edges) whose mean frame colours differ by at most merge_colour (rgb in [0, 1]) are one segment. The
  shipped read merges at 0.2; 0 merges nothing. The ids of merged segments are kept and carried in every row.
columns:
  ARI-FG: segmentation.ari_fg.mean
  MSC-FG: segmentation.msc_fg.mean
  ARI: segmentation.ari.mean
  MOTA: tracking.mota
  ID switches per video: tracking.num_switches/items
candidates:
  - name: merge 0.1
    options: {merge_colour: 0.1}
  - name: shipped (merge 0.2)
    options: {}
  - name: merge 0.3
    options: {merge_colour: 0.3}
