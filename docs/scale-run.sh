#!/usr/bin/env bash
# Scale proof: synth -> convert -> inspect --verify -> train slice (streamed) -> eval val -> submit test.
# Usage: docs/scale-run.sh N  (scenes over all splits, AV1 proportions; DATASET=av2: Argoverse 2's
# format and proportions). Resumable: a step whose .done exists is skipped.
set -u
N=$1; DATASET=${DATASET:-av1}; W=${SCALE_DIR:-/tmp/admbench-scale}/$DATASET-n$N
[ $DATASET = av1 ] && [ -d ${SCALE_DIR:-/tmp/admbench-scale}/n$N ] && W=${SCALE_DIR:-/tmp/admbench-scale}/n$N  # older runs' folder
mkdir -p $W
export OMP_NUM_THREADS=1  # run from the repository root with admbench on PATH
if [ $DATASET = av2 ]; then  # 199,908 / 24,988 / 24,984 scenarios
  VF=0.10000000000000000; TF=0.09998399231631183
  SYNTH=(--format av2); CONVERT=(--dataset av2 --root $W/raw); SUBMISSION=$W/test.parquet
else  # 205,942 / 39,472 / 78,143 scenes
  VF=0.12199396087860871; TF=0.2415123146771666
  SYNTH=(); CONVERT=(--root $W/raw --maps $W/raw/map_files); SUBMISSION=$W/test.h5
fi
step() { # name, command...
  local name=$1; shift
  [ -f $W/$name.done ] && return 0
  echo "== $name $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)" >> $W/log
  local l0=$(cut -d' ' -f1 /proc/loadavg) t0=$(date +%s)
  /usr/bin/time -v -o $W/$name.time nice -n 10 "$@" > $W/$name.out 2> $W/$name.err &
  local tp=$!; nice -n 10 python3 "$(dirname "$0")/scale-memwatch.py" $tp $W/$name.treerss & 
  wait $tp; local rc=$? t1=$(date +%s) l1=$(cut -d' ' -f1 /proc/loadavg)
  echo "$name rc=$rc wall=$((t1-t0))s load=$l0..$l1 $(grep 'Maximum resident' $W/$name.time) tree_peak_kB=$(cat $W/$name.treerss 2>/dev/null)" >> $W/log
  [ $rc = 0 ] && echo "$*" > $W/$name.done || exit 1
}
cat > $W/small.toml <<T
[model]
hidden = 32
num_heads = 4
num_temporal_layers = 2
num_global_layers = 1
[train]
val_split = "none"
T
step synth admbench synth "${SYNTH[@]}" --out $W/raw --scenes $N --val-fraction $VF --test-fraction $TF --workers 2 --json --overwrite
step convert admbench convert "${CONVERT[@]}" --out $W/shards --workers 2 --no-mcap-viz
step verify admbench inspect $W/shards --verify
step train admbench train --stage 1 --model hivt --config $W/small.toml --shards $W/shards --out $W/run --max-steps ${STEPS:-40} --batch-size 32 --epochs 1 --no-progress --num-threads 1
# eval and submit run one torch thread each: side by side they use both cores
step eval admbench eval --checkpoint $W/run/stage1.pt --shards $W/shards --split val --batch-size 64 --out $W/eval --device cpu &
step submit admbench submit --checkpoint $W/run/stage1.pt --shards $W/shards --split test --out $SUBMISSION --batch-size 64 --device cpu &
wait
[ -f $W/eval.done ] && [ -f $W/submit.done ] || exit 1
du -sb $W/raw $W/shards $W/shards/* $SUBMISSION > $W/bytes 2>/dev/null
echo "== all done $(date -u +%T)" >> $W/log
