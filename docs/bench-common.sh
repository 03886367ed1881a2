# The setup both session scripts share (docs/bench-session8.sh, docs/bench-session9.sh): the
# checkouts and data they compare, a timestamped log line, and `e2e`, one `admbench convert` run
# from a given checkout under /usr/bin/time (then the Parquet bytes it wrote). Sourced, not run.
set -u
BEFORE=${BEFORE:?}; AV2=${AV2:?}
A=${A:-../shared/data/argoverse1}; A=$(cd "$A" && pwd); HERE=$PWD; PY=${PY:-python}
log() { echo "== $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg) $*"; }
AV1=(--root "$A"/forecasting_train_mini.tar.gz "$A"/forecasting_val_mini.tar.gz "$A"/forecasting_test_mini.tar.gz --maps "$A"/map_files)
e2e() { # tree label args...
  local tree=$1 label=$2; shift 2; rm -rf /tmp/bench-o; log "$label $(basename "$tree")"
  (cd "$tree" && /usr/bin/time -f "wall %e s user %U s sys %S s parent max RSS %M kB" \
     $PY -m admbench convert "$@" --out /tmp/bench-o --workers 2 2>&1 >/dev/null | tail -1)
  echo "   parquet bytes $(find /tmp/bench-o -name '*.parquet' -printf '%s\n' | awk '{s+=$1} END {print s}')"
}
