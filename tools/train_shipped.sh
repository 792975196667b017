#!/usr/bin/env bash
# Reproduce the shipped models (eva_ros/models/shipped/) and their evaluation (docs/):
# simulate 300 throws, cache the windows, train EVS, RGB and Fusion (and the 25 Hz EVS for
# the frame-rate comparison), export ONNX, evaluate on test1 and test2.
#
#   tools/train_shipped.sh [simulate|dataset|train|export|evaluate|all]   (default: all)
#
# Sized for a 2-core CPU machine: ~20 min of simulation, ~3 min of caching, the training
# budgets below (minutes of wall time; early stopping may end a run sooner).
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
  # Half the throws with raw Bayer frames (as the IMX219 on the drone and the bundled bags),
  # half with processed rgb8 (the simulator's default), so the RGB branch learns both.
  $EVA simulate --out "$DATA/sim" --seed 0 --first 0 -n 150 --total 300 --split \
    --jobs "$JOBS" --max-duration 1.3 --rgb-encoding bayer_rggb8 --no-progress
  cp "$DATA/sim/splits.json" "$DATA/splits_bayer.json"
  $EVA simulate --out "$DATA/sim" --seed 0 --first 150 -n 150 --total 300 --split \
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
}

train() {
  # Dropout 0.1 instead of the paper's 0.5: with the ~20 epochs this CPU budget allows,
  # 0.5 kept the EVS model at the predict-the-median level for its first 6 epochs
  # (val 449 mm / 188 ms, the median's 449 mm / 198 ms); 0.1 learnt from the start.
  mkdir -p "$DATA/runs"
  local common=(--data "$DATA/cache" --dropout 0.1)
  $EVA train "${common[@]}" --modality evs --out "$DATA/runs/evs.pt" --max-minutes 12
  $EVA train "${common[@]}" --modality rgb --out "$DATA/runs/rgb.pt" --max-minutes 11
  $EVA train "${common[@]}" --modality fusion --out "$DATA/runs/fusion.pt" --max-minutes 20
  $EVA train "${common[@]}" --modality evs --windows 2 --out "$DATA/runs/evs25.pt" \
    --max-minutes "${EVS25_MINUTES:-6}"
}

export_models() {
  mkdir -p "$OUT"
  for m in evs rgb fusion; do
    cp "$DATA/runs/$m.pt" "$OUT/$m.pt"
    $EVA export "$OUT/$m.pt"
  done
  cp "$DATA/runs/evs25.pt" "$OUT/evs25.pt"  # for the frame-rate comparison (no ONNX: size)
}

evaluate() {
  for split in test1 test2; do
    $EVA evaluate --data "$DATA/cache" --split "$split" --out-dir docs \
      --model "EVS=$OUT/evs.pt" --model "RGB=$OUT/rgb.pt" --model "Fusion=$OUT/fusion.pt" \
      --model "EVS 25 Hz=$OUT/evs25.pt" --baseline
  done
}

case "$stage" in
  simulate) simulate ;;
  dataset) dataset ;;
  train) train ;;
  export) export_models ;;
  evaluate) evaluate ;;
  all) simulate; dataset; train; export_models; evaluate ;;
  *) echo "usage: $0 [simulate|dataset|train|export|evaluate|all]" >&2; exit 2 ;;
esac
