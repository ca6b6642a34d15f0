# APEX's object filtering (thesis sec. 4.3.3) at inference, the shipped read otherwise, on the validation videos:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/apex_filter.yaml
pipeline: apex
data: data/pushing
split: val
description: >
  The presence a candidate needs (pres_threshold) and the pixels it must hold the majority in (filter_min_mass)
  to count as a present object, with the shipped checkpoint (models/apex_cpu) and its read. The shipped model
  filters at 0.7 and 4 pixels; it was trained with 0.5.
candidates:
  - name: shipped
    options: {}
  - name: presence 0.5
    options: {pres_threshold: 0.5}
  - name: presence 0.6
    options: {pres_threshold: 0.6}
  - name: presence 0.8
    options: {pres_threshold: 0.8}
  - name: mass 2
    options: {filter_min_mass: 2}
  - name: mass 8
    options: {filter_min_mass: 8}
