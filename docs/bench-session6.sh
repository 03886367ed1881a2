#!/bin/bash
# The README's benchmark rows of the sixth session, in one quiet window. Run from this checkout
# (the revision after). BEFORE: a checkout of this session's starting main (4d40c43); BASE13: a
# checkout of main when issue 13 was filed (f3b4ed2); TRAIN_SHARDS: a small AV1 city converted by
# BASE13 (its reader must read them); AV2: `admbench synth --format av2 --scenes 2000` (the
# default city); A: the folder of the three real mini archives and map_files.
# Each end-to-end convert runs from its own checkout (cd): a worker forked by the fork server puts
# the working directory first on sys.path, so running the baseline from another checkout's folder
# would convert with that folder's code.
set -u
BEFORE=${BEFORE:?}; BASE13=${BASE13:?}; TRAIN_SHARDS=${TRAIN_SHARDS:?}; AV2=${AV2:?}
A=${A:-../shared/data/argoverse1}; A=$(cd "$A" && pwd); HERE=$PWD
log() { echo "== $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg) $*"; }
e2e() { # tree label args...
  local tree=$1 label=$2; shift 2; rm -rf /tmp/bench-o
  (cd "$tree" && PYTHONPATH=$tree /usr/bin/time -f "$label $(basename "$tree") wall %e s user %U s sys %S s" \
     admbench convert "$@" --out /tmp/bench-o --workers 2 >/dev/null)
}
log inference; admbench bench inference --baseline "$BASE13" --threads 2 --rounds 4 --slow-repeats 1
log train; admbench bench train --shards "$TRAIN_SHARDS" --hidden 128 --steps 4 --rounds 2 --warmup 1 --num-threads 1 --baseline "$BASE13"
AV1=(--root "$A"/forecasting_train_mini.tar.gz "$A"/forecasting_val_mini.tar.gz "$A"/forecasting_test_mini.tar.gz --maps "$A"/map_files)
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do log; e2e "$tree" "av1 viz-off round $r" "${AV1[@]}" --no-mcap-viz; done; done
for tree in "$HERE" "$BEFORE"; do log; e2e "$tree" "av1 viz-on" "${AV1[@]}"; done
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do log; e2e "$tree" "av2 viz-off round $r" --dataset av2 --root "$AV2" --no-mcap-viz; done; done
log bench-convert-av1; admbench bench convert --root "$A" --maps "$A"/map_files --workers 2
log bench-convert-av2; admbench bench convert --dataset av2 --root "$AV2" --workers 2
log smoke; python -m pytest -q -p no:cacheprovider --durations=3 tests/test_scale.py -k paper_profile_smoke_run
log done
