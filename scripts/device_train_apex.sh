#!/usr/bin/env bash
# APEX training on a lent accelerator, in ONE call of the device tool (docs/apex.md, "Training on an accelerator").
#
#   scripts/device_train_apex.sh --prepare     # here, on the CPU machine: data/pushing -> devpack/ (WebP, < 48 MiB),
#                                              # the wheels the device image lacks -> .whl/ (both git-ignored)
#   device tool: run(command="bash scripts/device_train_apex.sh", carry=["devpack", ".whl"], timeout_s=590)
#   DEVICE=cpu MINUTES=0.3 TRAIN_VIDEOS=40 DEADLINE=99999 OUT=/tmp/dry bash scripts/device_train_apex.sh  # dry run on the CPU
#
# On the device machine (python3 with torch, numpy, scipy, scikit-learn, pandas, pillow, tqdm; no package index)
# it trains three variants of the shipped two-stage recipe AT ONCE on the one GPU (RUNS below), each stage for
# MINUTES of wall time (whatever still runs at DEADLINE seconds is stopped), with the training's own validation on
# the packed val videos, and writes under $OUT (what the tool brings back: at most 8 files, two folders down) per
# run: model.pt (stage 2's best.pt; stage1.pt where stage 2 left none) and log.jsonl (stage 1's log, then stage 2's).
# Compare them afterwards, here, on the npz val videos: benchmarks/compare_options.py with a candidates file whose
# candidates name each model.pt as their checkpoint option (the shipped read is then applied to each), and the
# frame rate measured on this machine (workcell bench apex).
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ ${1:-} == -h || ${1:-} == --help ]]; then
  sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'
  exit 0
fi

if [[ ${1:-} == --prepare ]]; then
  PY=.venv/bin/python
  [[ -f data/pushing/train/DONE && -f data/pushing/val/DONE ]] || {
    echo "data/pushing/{train,val} incomplete: generate them first (scripts/reproduce_models.sh apex's counts)"; exit 1; }
  rm -rf devpack
  $PY -m apex_tracker.pack data/pushing --out devpack --splits train --quality 90 --max-mib 46
  $PY -m apex_tracker.pack data/pushing --out devpack --splits val --limit 20 --quality 90 --max-mib 48  # the total
  rm -rf .whl && mkdir -p .whl
  .venv/bin/pip download -q --no-deps --only-binary=:all: motmetrics==1.4.0 xmltodict==1.1.1 -d .whl
  du -sh devpack .whl
  echo "travels: $(git ls-files -z | xargs -0 du -cb | tail -n1 | cut -f1) bytes tracked + devpack + .whl (limit 64 MiB)"
  exit 0
fi

DEVICE=${DEVICE:-cuda}
MINUTES=${MINUTES:-3.25}  # per stage: 2 stages + start-up, smoke and validations fit a 590 s call
DEADLINE=${DEADLINE:-550} # seconds after the start: every training still running then is stopped, and what exists is copied
OUT=${OUT:?OUT must name the folder the results go to (the device tool sets it)}
WORK=${WORK:-/tmp/apex_device_runs}
PY=${PY:-python3}
DATA=${DATA:-devpack}

if [[ -d .whl ]] && ls .whl/*.whl >/dev/null 2>&1; then
  $PY -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/apex_site .whl/*.whl
  export PYTHONPATH=/tmp/apex_site:${PYTHONPATH:-}
fi
export PYTHONPATH=src/apex_tracker:src/workcell:${PYTHONPATH:-}
export PYTHONUNBUFFERED=1
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true
$PY -c "import torch, motmetrics, sklearn, apex_tracker.train as t; print('torch', torch.__version__, 'cuda', torch.cuda.is_available()); print('device', t.resolve_device('$DEVICE'))"
[[ -f $DATA/train/DONE ]] || { echo "$DATA/train is not a complete pack (scripts/device_train_apex.sh --prepare)"; exit 1; }

# name | stage-1 overrides (the shipped two-stage recipe otherwise) | batch. Stage 1 trains the cpu preset's network
# with the thesis's propagation (STAGE1), stage 2 the cpu preset itself, fine-tuned from it; both validate with the
# thesis's read (TRAIN_READ), as scripts/reproduce_models.sh trains the shipped model.
RUNS=(
  "r64|--set batch_size=16"                             # the shipped architecture and recipe, 4x the batch
  "r64g8|--set batch_size=16 --set grid=8"              # discovery cells of 8 model pixels (16 at 128): the small objects next to the gripper
  "r128|--set batch_size=16 --set image_size=128"       # the thesis's resolution, the shipped architecture otherwise
)
TRAIN_READ=(--set pres_threshold=0.5 --set readout=masks --set readout_size=0 --set readout_local=false
            --set merge_colour=0 --set merge_keep_id=false --set merge_carry_id=false)
STAGE1=(--set prop_residual=false --set prop_keep_by_mass=false --set inclusive_kl=false --set max_objects=6 --set max_scale=0.5)
TRAIN_VIDEOS=${TRAIN_VIDEOS:-800}  # the dry run reads fewer
COMMON=(--config cpu --data "$DATA" --device "$DEVICE" --max-minutes "$MINUTES" --iterations 100000 --quiet
        --train-videos "$TRAIN_VIDEOS" --set val_every=1500 --set threads=4 "${TRAIN_READ[@]}")

rm -rf "$WORK" && mkdir -p "$WORK"
# smoke first (a few iterations of each), so that a broken run costs seconds, not the lease
for spec in "${RUNS[@]}"; do
  name=${spec%%|*}; read -r -a over <<< "${spec#*|}"
  $PY -m apex_tracker.train "${COMMON[@]}" "${STAGE1[@]}" "${over[@]}" --out "$WORK/smoke_$name" --iterations 3 --train-videos 8 --set val_every=3 --set val_videos=1 \
    > "$WORK/smoke_$name.txt" 2>&1 || { cat "$WORK/smoke_$name.txt"; exit 1; }
done
first=${RUNS[0]%%|*}; read -r -a over <<< "${RUNS[0]#*|}"
$PY -m apex_tracker.train "${COMMON[@]}" "${over[@]}" --init "$WORK/smoke_$first/best.pt" --out "$WORK/smoke2_$first" \
  --iterations 3 --train-videos 8 --set val_every=3 --set val_videos=1 > "$WORK/smoke2_$first.txt" 2>&1 || { cat "$WORK/smoke2_$first.txt"; exit 1; }
echo "smoke: all runs start (stage 2 of $first too)"

left() { echo $((DEADLINE - SECONDS > 1 ? DEADLINE - SECONDS : 1)); }
recipe() {  # name, stage-1 overrides...
  local name=$1; shift
  timeout "$(left)" $PY -m apex_tracker.train "${COMMON[@]}" "${STAGE1[@]}" "$@" --out "$WORK/$name/stage1" > "$WORK/$name/stage1.txt" 2>&1 || true
  [[ -f $WORK/$name/stage1/best.pt ]] || { echo "$name: stage 1 left no checkpoint"; return 1; }
  timeout "$(left)" $PY -m apex_tracker.train "${COMMON[@]}" "$@" --init "$WORK/$name/stage1/best.pt" \
    --out "$WORK/$name/stage2" > "$WORK/$name/stage2.txt" 2>&1
}
pids=()
for spec in "${RUNS[@]}"; do
  name=${spec%%|*}; read -r -a over <<< "${spec#*|}"
  mkdir -p "$WORK/$name"
  recipe "$name" "${over[@]}" &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done

for spec in "${RUNS[@]}"; do
  name=${spec%%|*}
  mkdir -p "$OUT/$name"
  for s in stage1 stage2; do
    [[ -f $WORK/$name/$s.txt ]] && tail -n 3 "$WORK/$name/$s.txt" | sed "s/^/$name $s: /"
    cat "$WORK/$name/$s/log.jsonl" >> "$OUT/$name/log.jsonl" 2>/dev/null || true
  done
  if [[ -f $WORK/$name/stage2/best.pt ]]; then cp "$WORK/$name/stage2/best.pt" "$OUT/$name/model.pt"
  elif [[ -f $WORK/$name/stage1/best.pt ]]; then cp "$WORK/$name/stage1/best.pt" "$OUT/$name/stage1.pt"; echo "$name: stage 1 only"
  else echo "$name: no checkpoint"; fi
done
exit $status
