#!/bin/bash
# Small runs of every algorithm, made with the code of one checkout, for
# benchmarks/compare_runs.py (docs/RELIABILITY.md, "Determinism"):
#   git worktree add --detach /tmp/before REV && ln -s "$PWD/.venv" /tmp/before/.venv
#   benchmarks/equivalence_runs.sh /tmp/before /tmp/eq/before
#   benchmarks/equivalence_runs.sh "$PWD" /tmp/eq/after
#   .venv/bin/python benchmarks/compare_runs.py /tmp/eq/before /tmp/eq/after
# CODE: a checkout whose .venv can run (run as a module from it, so its own code is imported);
# OUT: the runs (replaced); the two reacher datasets are collected once next to OUT.
# The locomotion runs need datasets/halfcheetah-medium and datasets/hopper-medium in CODE.
set -e
CODE=$(realpath "$1"); OUT=$(realpath -m "$2"); DATA=$(dirname "$OUT")/eq-data
rm -rf "$OUT"; mkdir -p "$OUT" "$DATA"
cd "$CODE"
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
RC=".venv/bin/python -m rc_offline.cli"
[ -d "$DATA/arm1-euclid" ] || $RC collect --robot arm1 --task euclid --policy mixed --episodes 100 --out "$DATA/arm1-euclid"
[ -d "$DATA/arm2-manhattan" ] || $RC collect --robot arm2 --task manhattan --policy mixed --episodes 100 --out "$DATA/arm2-manhattan"
A1="$DATA/arm1-euclid"; A2="$DATA/arm2-manhattan"
T="$RC transfer --threads 1 --no-video --quiet"
$T --robot arm2 --task manhattan --updates 400 --eval-every 200 --seed 3 --source "$A1" --out "$OUT/single"
$T --robot arm2 --task manhattan --updates 200 --eval-every 100 --seeds 0,1 --source "$A1" --out "$OUT/single2" --explore-theta 0.5
$T --algorithm cotrain --source "$A1" --robot arm2 --task manhattan --updates 200 --eval-every 100 --budget 150 --seed 1 --out "$OUT/cotrain"
$T --algorithm cotrain --source "$A1" "$A2" --robot arm2 --task manhattan --updates 200 --eval-every 100 --budget 150 --seeds 0,1 --out "$OUT/cotrain2"
$T --algorithm multi --source "$A1" "$A2" --robot arm1 --task manhattan --updates 200 --eval-every 100 --budget 150 --seed 2 --out "$OUT/multi"
$T --algorithm multi --source "$A1" "$A2" --robot arm2 --task euclid --updates 200 --eval-every 100 --budget 150 --seed 2 --out "$OUT/multi21"
$T --baseline target --robot arm2 --task manhattan --updates 200 --eval-every 100 --seed 0 --out "$OUT/target"
$T --baseline source --robot arm2 --task manhattan --updates 200 --eval-every 100 --seed 0 --source "$A1" --out "$OUT/source"
$T --source datasets/halfcheetah-medium --robot halfcheetah-gravity-0.5 --task halfcheetah-forward --compensation both \
   --actor-rows source --updates 300 --eval-every 150 --eval-episodes 2 --budget 300 --model-warmup 50 --seed 0 --out "$OUT/hc_both"
$T --source datasets/hopper-medium --robot hopper-v5 --task hopper-target-speed --updates 200 --eval-every 100 \
   --eval-episodes 2 --budget 200 --seed 0 --out "$OUT/hop_task"
echo "runs in $OUT"
