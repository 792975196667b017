#!/usr/bin/env bash
# Reproduce the shipped models (eva_ros/models/shipped/) and their evaluation (docs/):
# simulate 300 throws, cache the windows, train the tracker's ball detectors (events only,
# events + RGB) and the paper's EVS, RGB and Fusion (and the 25 Hz EVS for the frame-rate
# comparison), export ONNX and int8, evaluate on test1 and test2.
#
#   tools/train_shipped.sh [simulate|dataset|train|export|evaluate|compress|compress-report|
#                           calibrate|all]
#   (default: all = simulate, dataset, train, export, evaluate)
#
# Sized for a 2-core CPU machine: ~15 min of simulation and caching, ~26 min of training
# (the budgets below are minutes of wall time; early stopping ended every shipped run
# sooner), ~6 min of export and evaluation; the compression study ~40 min more.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
PY=${PY:-.venv/bin/python}
DATA=${DATA:-data}
OUT=${OUT:-eva_ros/models/shipped}
JOBS=${JOBS:-2}
stage=${1:-all}
EVA="$PY -m eva_ros.cli"

simulate() {
  # A drone in the field: no barrier in front of it (the simulator's default), throws aimed
  # at and labelled on the drone's plane x = 0 (label rule 'plane', docs/simulator.md).
  # (--barrier would write the ABCD set-up: the plexiglass barrier, the paper's labels.)
  # Bags already in $DATA/sim are kept (a run resumes); one made with another config, e.g.
  # a barrier recording of an earlier run, is refused: remove $DATA/sim first.
  # Half the throws with raw Bayer frames (as the IMX219 on the drone and the bundled bags),
  # half with processed rgb8 (the simulator's default), so the RGB branch learns both.
  # Ten shared rooms (recording i in room i mod 10, each with its lamps, drone place and
  # ball), like the paper's one-lab set: with a room of its own per recording the RGB
  # branch recognised the recording by its background (docs/models.md).
  $EVA simulate --out "$DATA/sim" --seed 0 --first 0 -n 150 --total 300 --split --rooms 10 \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding bayer_rggb8 --no-progress
  cp "$DATA/sim/splits.json" "$DATA/splits_bayer.json"
  $EVA simulate --out "$DATA/sim" --seed 0 --first 150 -n 150 --total 300 --split --rooms 10 \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding rgb8 --no-progress
  cp "$DATA/sim/splits.json" "$DATA/splits_rgb8.json"
  "$PY" - "$DATA" <<'EOF'
import json, sys
d = sys.argv[1]
out = {}
for part in ('bayer', 'rgb8'):
    for split, names in json.load(open(f'{d}/splits_{part}.json')).items():
        out.setdefault(split, []).extend(names)
json.dump(out, open(f'{d}/splits.json', 'w'), indent=1)
print({k: len(v) for k, v in out.items()})
EOF
}

dataset() {
  $EVA dataset "$DATA/sim" --splits "$DATA/splits.json" --out "$DATA/cache" --jobs "$JOBS"
  # the same windows, each paired with the latest frame received when it closed (the
  # node's image_pairing latest, Fusion's default: no wait for the camera; docs/models.md)
  $EVA dataset "$DATA/sim" --splits "$DATA/splits.json" --out "$DATA/cache_latest" \
    --image-pairing latest --jobs "$JOBS"
}

train() {
  # Dropout 0.1 instead of the paper's 0.5: with the ~20 epochs this CPU budget allows,
  # 0.5 kept the EVS model at the predict-the-median level for its first 6 epochs
  # (val 449 mm / 188 ms, the median's 449 mm / 198 ms); 0.1 learnt from the start.
  # Two runs at a time, one core each (faster in all than one run on two cores); Fusion
  # starts its branches from the trained EVS and RGB encoders and keeps them fixed, training
  # attention and output layer: trained end to end it over-fits in 2-3 epochs (docs/models.md);
  # on the latest-frame pairing (cache_latest), as it runs in the node by default.
  # The ball detectors of the tracker (events only; events + RGB, half-width encoders)
  # in one lane, the paper's models in the other: two runs at a time, one core each.
  mkdir -p "$DATA/runs"
  local common=(--data "$DATA/cache" --dropout 0.1 --threads 1 --no-progress)
  local r="$DATA/runs"
  local m=${TRAIN_MINUTES_SCALE:-1}
  { $EVA train "${common[@]}" --task detect --modality evs --out "$r/evs_det.pt" \
      --max-minutes "$((14 * m))" > "$r/evs_det.log" 2>&1 &&
    $EVA train "${common[@]}" --task detect --modality fusion --out "$r/fusion_det.pt" \
      --max-minutes "$((10 * m))" > "$r/fusion_det.log" 2>&1; } &
  { $EVA train "${common[@]}" --modality evs --out "$r/evs.pt" --max-minutes "$((10 * m))" \
      > "$r/evs.log" 2>&1 &&
    $EVA train "${common[@]}" --modality rgb --out "$r/rgb.pt" --max-minutes "$((6 * m))" \
      > "$r/rgb.log" 2>&1 &&
    $EVA train --data "$DATA/cache_latest" "${common[@]:2}" --modality fusion \
      --init-events "$r/evs.pt" --init-rgb "$r/rgb.pt" \
      --freeze-branches --out "$r/fusion.pt" --max-minutes "$((5 * m))" > "$r/fusion.log" 2>&1 &&
    $EVA train "${common[@]}" --modality evs --windows 2 --out "$r/evs25.pt" \
      --max-minutes "$((5 * m))" > "$r/evs25.log" 2>&1; } &
  wait_all
  tail -n 1 "$r"/{evs_det,fusion_det,evs,rgb,fusion,evs25}.log
}

wait_all() {  # wait for every background job; fail if one failed
  local failed=0
  for job in $(jobs -p); do wait "$job" || failed=1; done
  return "$failed"
}

export_models() {
  mkdir -p "$OUT"
  for m in evs rgb fusion evs_det fusion_det; do
    cp "$DATA/runs/$m.pt" "$OUT/$m.pt"
    $EVA export "$OUT/$m.pt"
  done
  cp "$DATA/runs/evs25.pt" "$OUT/evs25.pt"  # for the frame-rate comparison (no ONNX: size)
  # the integer graphs (models evs-int8, fusion-int8, and the trackers' detectors),
  # calibrated on 256 training windows
  for m in evs fusion evs_det fusion_det; do
    local calib="$DATA/cache"
    [ "$m" = fusion ] && calib="$DATA/cache_latest"  # as it was trained and runs
    $EVA int8 "$OUT/$m.pt" -o "$OUT/$m.int8.onnx" --calib "$calib"
  done
}

evaluate() {
  for split in test1 test2; do
    # each image model on the windows paired as it was trained (Fusion: cache_latest); in
    # float (ONNX Runtime): the reference that bench/bench_inference.py compares others with
    $EVA evaluate --data "$DATA/cache" --paired-data "$DATA/cache_latest" --split "$split" \
      --backend onnxruntime --out-dir docs \
      --model "EVS=$OUT/evs.pt" --model "RGB=$OUT/rgb.pt" --model "Fusion=$OUT/fusion.pt" \
      --model "EVS 25 Hz=$OUT/evs25.pt" --model "Tracker EVS=$OUT/evs_det.pt" \
      --model "Tracker Fusion=$OUT/fusion_det.pt" --sequence "GRU EVS=$OUT/seq_evs.pt" \
      --baseline
  done
}

compress() {
  # The compression study (README "Compressed event models"): every variant fine-tuned from
  # the shipped float EVS model (ReActNet: also its distillation teacher) with the same
  # budget, two at a time on one core each, then the test1 table and error-vs-OPs plot.
  mkdir -p "$DATA/runs"
  local minutes=${COMPRESS_MINUTES:-8}
  printf '%s\n' lsq+:8 lsq+:6 lsq+:4 lsq+:3 lsq+:2 dorefa irnet 'irnet*' reactnet |
    xargs -P "$JOBS" -I{} sh -c '
      v="$1"; name=$(echo "$v" | tr -d "+*:" ); case "$v" in irnet\*) name=irnetstar ;; esac
      case "$v" in lsq*) flag=--quant ;; *) flag=--binary ;; esac
      '"$EVA"' train --data "'"$DATA"'/cache" --dropout 0.1 --threads 1 --no-progress \
        --max-minutes '"$minutes"' --init "'"$OUT"'/evs.pt" $flag "$v" \
        --out "'"$DATA"'/runs/evs_$name.pt" > "'"$DATA"'/runs/evs_$name.log" 2>&1 &&
      echo "trained $v" || { echo "FAILED $v (see '"$DATA"'/runs/evs_$name.log)"; exit 255; }' _ {}
  compress_report
}

val_cache() {
  # $DATA/sim_$1 as one split 'val' (every throw in it): $DATA/cache_$1
  "$PY" -c 'import json, os, sys; d, name = sys.argv[1:]; json.dump({"val": sorted(
    n for n in os.listdir(f"{d}/sim_{name}") if n.startswith("throw_"))},
    open(f"{d}/splits_{name}.json", "w"))' "$DATA" "$1"
  $EVA dataset "$DATA/sim_$1" --splits "$DATA/splits_$1.json" --out "$DATA/cache_$1" \
    --jobs "$JOBS" --no-progress
}

calibrate() {
  # The tracker's output_sigma_scale (TrackerConfig; docs/tracker.md): fitted on held-out
  # throws, val and a calibration set of 60 more in the same ten rooms (recordings 300-359
  # of the same master seed: new throws, half Bayer, half rgb8); test1 and test2 only shown.
  $EVA simulate --out "$DATA/sim_calib" --seed 0 --first 300 -n 30 --total 360 --rooms 10 \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding bayer_rggb8 --no-progress
  $EVA simulate --out "$DATA/sim_calib" --seed 0 --first 330 -n 30 --total 360 --rooms 10 \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding rgb8 --no-progress
  val_cache calib
  # a check in rooms no model saw: 60 throws of another master seed (its own ten rooms,
  # neither the training set's nor the planner benchmark's, seed 7001)
  $EVA simulate --out "$DATA/sim_rooms" --seed 8001 --first 0 -n 60 --total 60 --rooms 10 \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding bayer_rggb8 --no-progress
  val_cache rooms
  "$PY" tools/calibrate_tracker.py --detector "$OUT/evs_det.pt" --fit "$DATA/cache:val" \
    --fit "$DATA/cache_calib:val" --check "$DATA/cache:test1" --check "$DATA/cache:test2" \
    --check "$DATA/cache_rooms:val"
}

compress_report() {
  local r="$DATA/runs"
  $EVA compress-report --data "$DATA/cache" --split test1 --out-dir docs --name compress_test1 \
    --model "float=$OUT/evs.pt" --model "lsq+:8=$r/evs_lsq8.pt" --model "lsq+:6=$r/evs_lsq6.pt" \
    --model "lsq+:4=$r/evs_lsq4.pt" --model "lsq+:3=$r/evs_lsq3.pt" \
    --model "lsq+:2=$r/evs_lsq2.pt" --model "binary:dorefa=$r/evs_dorefa.pt" \
    --model "binary:irnet=$r/evs_irnet.pt" --model "binary:irnet*=$r/evs_irnetstar.pt" \
    --model "binary:reactnet=$r/evs_reactnet.pt"
}

case "$stage" in
  simulate) simulate ;;
  dataset) dataset ;;
  train) train ;;
  export) export_models ;;
  evaluate) evaluate ;;
  compress) compress ;;
  compress-report) compress_report ;;
  calibrate) calibrate ;;
  all) simulate; dataset; train; export_models; evaluate ;;
  *) echo "usage: $0 [simulate|dataset|train|export|evaluate|compress|compress-report|calibrate|all]" >&2
     exit 2 ;;
esac
