#!/usr/bin/env bash
# Reproduce the shipped checkpoints on this 2-core CPU machine (no GPU).
#
#   scripts/reproduce_models.sh apex        # models/apex_cpu: 60 min + 56 min of training (one core)
#   scripts/reproduce_models.sh dreamup3d   # models/dreamup3d_cpu: 75 min + 40 min of training (one core)
#   scripts/reproduce_models.sh dreamup3d_clutter  # models/dreamup3d_clutter_cpu: 6 h of training (one core), resumable
#   scripts/reproduce_models.sh tool_synthesis  # models/tool_synthesis_cpu: 55 min of training (one core), then Table 3.1
#   scripts/reproduce_models.sh --help
#
# Data are generated first when missing (pushing: 800/40/100 videos, about 27 min with one worker;
# tabletop: 2000/200/200 scenes, about 13 min with two workers). Runs go to runs/repro_*; the result
# is written to models/<name>_repro (the shipped models/ are not touched). DreamUp3D's wall times are
# the --max-minutes of the shipped runs, so a busier machine gets fewer iterations in the same time.
# APEX stops at the shipped runs' iteration counts instead (--stop-at 4890 for stage 1, 3871 for stage 2),
# so with one thread and the same data copy it repeats the shipped weights bit for bit and then says so;
# freshly generated pushing data differ a little from the shipped model's copy, and so do the weights then.
# A slower machine takes longer than the shipped 60 + 56 min. The shipped runs used bf16 autocast on a CPU
# with native bf16; on one without it (e.g. an AMD EPYC, AVX2 only) training runs in fp32 (workcell.numerics),
# an APEX step takes about 1.0 s on one thread instead of 0.58 s (0.69 s on two;
# benchmarks/results/apex_step_time.md), so about 1.7x as long, and the weights differ (other arithmetic).
# An Intel Xeon with AVX-512 and no bf16 instructions: 1.02 s per step on one thread, 0.71 s on two
# (benchmarks/results/apex_step_time_xeon.md).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; }
[[ $# -eq 1 ]] || { usage; exit 2; }
WC=.venv/bin/workcell
PY=.venv/bin/python
JEMALLOC=$(ls /usr/lib/*-linux-gnu/libjemalloc.so.2 2>/dev/null | head -n1 || true)
export LD_PRELOAD=${JEMALLOC}
[[ -x $WC ]] || make setup

case "$1" in
  -h|--help) usage ;;
  apex)
    for split in train:800 val:40 test:100; do
      s=${split%%:*} n=${split##*:}
      [[ -f data/pushing/$s/DONE ]] || $WC dataset generate pushing --out data/pushing --split "$s" --scenes "$n" --workers 1
    done
    # both stages train and validate with the thesis's read (presence threshold 0.5, the mixing weights' argmax at
    # the model's resolution, no merges); the shipped read is written into the checkpoint afterwards (OPTS)
    TRAIN_READ=(--set pres_threshold=0.5 --set readout=masks --set readout_size=0 --set readout_local=false
                --set merge_colour=0 --set merge_keep_id=false --set merge_carry_id=false)
    # stage 1: the cpu preset's network with the thesis's propagation (learned presence, shared what-head,
    # exclusive KL), 6 carried slots and boxes of at most half the image side, from scratch
    $WC train apex --config cpu --data data/pushing --out runs/repro_apex_stage1 --threads 1 --stop-at 4890 --resume \
      "${TRAIN_READ[@]}" --set prop_residual=false --set prop_keep_by_mass=false --set inclusive_kl=false \
      --set max_objects=6 --set max_scale=0.5
    # stage 2: the cpu preset (residual propagation, propagated presence by mask mass, boxes of at most 0.3 of
    # the image side, 8 carried slots, the thesis's inclusive KL), fine-tuned from stage 1
    $WC train apex --config cpu --data data/pushing --out runs/repro_apex_stage2 --init runs/repro_apex_stage1/best.pt \
      "${TRAIN_READ[@]}" --threads 1 --stop-at 3871
    # the cpu preset's inference options (the shipped read); the weights are not touched
    OPTS=(--set pres_threshold=0.7 --set readout=posterior --set readout_size=128 --set readout_local=true
          --set merge_colour=0.2 --set merge_min_border=4 --set merge_keep_id=true --set merge_carry_id=true)
    $PY -m apex_tracker.evaluate --checkpoint runs/repro_apex_stage2/best.pt --data data/pushing --split test \
      "${OPTS[@]}" --out runs/repro_apex_stage2/eval_test.json
    $PY -m apex_tracker.card --run runs/repro_apex_stage2 --out models/apex_cpu_repro \
      --eval runs/repro_apex_stage2/eval_test.json --data data/pushing --test test "${OPTS[@]}" \
      --command "scripts/reproduce_models.sh apex"
    $PY -m apex_tracker.checkpoint models/apex_cpu_repro/model.pt --compare models/apex_cpu/model.pt \
      || echo "not the shipped weights (another CPU, torch build or thread count does other arithmetic)"
    ;;
  dreamup3d)
    [[ -f data/tabletop/test/DONE ]] || $WC dataset generate tabletop --out data/tabletop --split all --workers 2
    # stage 1: the cpu network from scratch, 20,000 iterations, shape voxels at their centres, lr 4e-4
    $WC train dreamup3d --config cpu --data data/tabletop --out runs/repro_dreamup3d_cpu --workers 1 --resume \
      --set train.voxel_jitter=false --lr 4e-4
    # stage 2: the cpu preset as it ships (shape voxels jittered inside their cells, lr 2e-4), fine-tuned from
    # stage 1 for 40 min; its config, inference options included, is the shipped one
    mkdir -p runs/repro_dreamup3d_jit
    ln -sf ../repro_dreamup3d_cpu/cache_train_cpu_512_all.npz runs/repro_dreamup3d_jit/
    $WC train dreamup3d --config cpu --data data/tabletop --out runs/repro_dreamup3d_jit --workers 1 \
      --init runs/repro_dreamup3d_cpu/last.pt --threads 1 --max-minutes 40
    # the shipped checkpoint is stage 2's last one
    $PY -m dreamup3d_perception.card --run runs/repro_dreamup3d_jit --which last --out models/dreamup3d_cpu_repro \
      --data data/tabletop --command "scripts/reproduce_models.sh dreamup3d"
    $WC evaluate data/tabletop --pred dreamup3d --option checkpoint=models/dreamup3d_cpu_repro/model.pt --option reconstruct=true \
      --split test -o reports/repro_dreamup3d_tabletop_test
    ;;
  dreamup3d_clutter)
    [[ -f data/clutter/test/DONE ]] || $WC dataset generate clutter --out data/clutter --split all --workers 2
    # the clutter_cpu preset stops at its budget of 6 h of training wall time over all chunks; run again (or
    # copy runs/dreamup3d_clutter_cpu/{last.pt,best/,log.jsonl} to another machine) to continue where a chunk ended
    OUT=runs/dreamup3d_clutter_cpu
    $WC train dreamup3d --config clutter_cpu --data data/clutter --out $OUT --workers 1 --threads 1 --resume
    # the shipped checkpoint is the best by validation ARI-FG (val split, view 0, 20 scenes)
    $PY -m dreamup3d_perception.card --run $OUT --which best --out models/dreamup3d_clutter_cpu_repro \
      --data data/clutter --kind clutter --command "scripts/reproduce_models.sh dreamup3d_clutter"
    $WC evaluate data/clutter --pred dreamup3d --option checkpoint=models/dreamup3d_clutter_cpu_repro/model.pt \
      --split test -o reports/repro_dreamup3d_clutter_test
    $PY -m dreamup3d_perception.card --run $OUT --which best --out models/dreamup3d_clutter_cpu_repro --no-weights \
      --data data/clutter --kind clutter --command "scripts/reproduce_models.sh dreamup3d_clutter" \
      --eval reports/repro_dreamup3d_clutter_test
    ;;
  tool_synthesis)
    # 16,000 / 800 / 1,250 instances (no simulator; training reads the first 10,000)
    [[ -f data/tools/test/DONE ]] || $WC dataset generate tools --out data/tools --split all --workers 2
    # the five stages of the cpu preset (reconstruction 20 min, task-driven 27 min, task-unaware 8 min, then
    # each predictor 8 min on imagined latents; each also ends at its step count), one thread
    RESUME=(); [[ -f runs/repro_tool_synthesis_cpu/last.pt ]] && RESUME=(--resume)
    $WC train tool_synthesis --config cpu --data data/tools --out runs/repro_tool_synthesis_cpu --threads 1 "${RESUME[@]}"
    $WC bench tool_synthesis --data data/tools --checkpoint runs/repro_tool_synthesis_cpu/model.pt \
      --out reports/repro_tool_synthesis_test
    $PY -m tool_synthesis.card --run runs/repro_tool_synthesis_cpu --out models/tool_synthesis_cpu_repro \
      --bench reports/repro_tool_synthesis_test.json --command "scripts/reproduce_models.sh tool_synthesis"
    ;;
  *) usage; exit 2 ;;
esac
