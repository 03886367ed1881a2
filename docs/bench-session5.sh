#!/bin/bash
# The README's before/after benchmark rows (fifth session). BASE: a checkout of the revision before
# (c788629); run from a checkout of the revision after, nothing else running. /tmp/av2s is
# `admbench synth --format av2 --out /tmp/av2s --scenes 600 --workers 2`; DEMO_SHARDS any converted
# AV1 city (the demo's shards were used); A the folder of the three real mini archives and map_files.
set -u
BASE=${BASE:?checkout before}; DEMO_SHARDS=${DEMO_SHARDS:?shards}; A=${A:-../shared/data/argoverse1}
log() { echo "== $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg) $*"; }
log inference; admbench bench inference --baseline "$BASE" --threads 2 --rounds 4 --slow-repeats 1
log train; admbench bench train --shards "$DEMO_SHARDS" --hidden 128 --steps 4 --rounds 2 --warmup 1 --num-threads 1 --baseline "$BASE"
log av2bench; admbench bench convert --dataset av2 --root /tmp/av2s --workers 2
for r in 1 2; do for tree in "$PWD" "$BASE"; do  # end-to-end wall clock, alternated
  rm -rf /tmp/bench-o; PYTHONPATH=$tree /usr/bin/time -f "$tree av1 round $r wall %e s" admbench convert \
    --root "$A"/forecasting_train_mini.tar.gz "$A"/forecasting_val_mini.tar.gz "$A"/forecasting_test_mini.tar.gz \
    --maps "$A"/map_files --out /tmp/bench-o --workers 2 --no-mcap-viz
done; done
for r in 1 2; do for tree in "$PWD" "$BASE"; do
  rm -rf /tmp/bench-o; PYTHONPATH=$tree /usr/bin/time -f "$tree av2 round $r wall %e s" admbench convert \
    --dataset av2 --root /tmp/av2s --out /tmp/bench-o --workers 2 --format parquet
done; done
log done
