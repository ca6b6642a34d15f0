# The shipped APEX read against the model alone, one post-process step at a time, on the validation videos:
#   .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/apex_readout.yaml
pipeline: apex
data: data/pushing
split: val
description: >
  The label readout of the shipped checkpoint (models/apex_cpu), from the shipped read (the SGMM posterior read
  at 128x128 near the model-resolution labels, touching segments of one colour merged, merged ids kept and carried)
  down to the model alone (the argmax of the mixing weights at the model's 64x64, one segment per present
  component, as the thesis reads it). The weights and the object filtering are the same in every row.
candidates:
  - name: shipped
    options: {}
  - name: ids not carried
    options: {merge_carry_id: false}
  - name: ids not kept
    options: {merge_keep_id: false, merge_carry_id: false}
  - name: no merge
    options: {merge_colour: 0, merge_keep_id: false, merge_carry_id: false}
  - name: posterior at 64x64
    options: {readout_size: 0, readout_local: false, merge_colour: 0, merge_keep_id: false, merge_carry_id: false}
  - name: model alone
    options: {readout: masks, readout_size: 0, readout_local: false, merge_colour: 0, merge_keep_id: false,
              merge_carry_id: false}
