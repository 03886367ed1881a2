#!/bin/bash
# The tenth session's figures (docs/models.md "Tenth session", README): how far an ADM forecast and
# a training step at the paper's size are from their matrix-product floor (`--floor`:
# admbench/bench/floor.py), beside ADM-5 against main when issue 13 was filed. Run from this
# checkout. BEFORE: a checkout of f3b4ed2; SHARDS: converted shards with a train split (the
# real mini archives converted by `admbench convert`, or the demo's shards).
set -u
BEFORE=${BEFORE:?}; SHARDS=${SHARDS:?}; PY=${PY:-python}
log() { echo "== $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg) $*"; }
for r in 1 2; do
  log "inference side by side, round $r"
  $PY -m admbench bench inference --baseline "$BEFORE" --threads 2 --rounds 4 --slow-repeats 1
  log "inference floor, 2 threads, round $r"
  $PY -m admbench bench inference --threads 2 --floor --slow-repeats 3
done
log "inference floor, 1 thread"
$PY -m admbench bench inference --threads 1 --floor --slow-repeats 2
for t in 2 1; do
  log "train floor, $t threads"
  $PY -m admbench bench train --shards "$SHARDS" --hidden 128 --steps 3 --warmup 1 --num-threads $t --floor
done
log done
