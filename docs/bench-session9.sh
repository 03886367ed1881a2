#!/bin/bash
# The ninth session's convert figures (docs/convert.md, README), this checkout beside BEFORE,
# alternated. Run from this checkout. BEFORE: a checkout of the session's starting main (8b8a156);
# AV2: `admbench synth --format av2 --scenes 2000` (the default city); A: the folder of the three
# real mini archives and map_files. Each run starts in its own checkout (cd): a worker forked by
# the fork server puts the working directory first on sys.path.
. "$(dirname "$0")/bench-common.sh"
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do
  log "bench-convert-av2 round $r $(basename "$tree")"
  (cd "$tree" && $PY -m admbench bench convert --dataset av2 --root "$AV2" --workers 2 | sed -n 3,12p)
done; done
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do
  log "bench-convert-av1 round $r $(basename "$tree")"
  (cd "$tree" && $PY -m admbench bench convert --root "$A" --maps "$A"/map_files --workers 2 | sed -n 3,12p)
done; done
for r in 1 2 3; do for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av1 viz-off round $r" "${AV1[@]}" --no-mcap-viz; done; done
for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av1 viz-on" "${AV1[@]}"; done
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av2 viz-off round $r" --dataset av2 --root "$AV2" --no-mcap-viz; done; done
log tree-peak  # the process tree's peak RSS around the command, default shard size
for args in "--dataset av2 --root $AV2" "${AV1[*]}"; do for tree in "$HERE" "$BEFORE"; do rm -rf /tmp/bench-o; (cd "$tree" && $PY -c "
import subprocess, sys, time
from admbench.bench.convert import TreeRSS
cmd = [sys.executable, '-m', 'admbench', 'convert', *'$args'.split(), '--out', '/tmp/bench-o', '--workers', '2']
with TreeRSS(0.05) as m:
    t = time.perf_counter(); subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print('$(basename "$tree")', cmd[4], 'viz on: wall %.2f s, process tree peak %.0f MB' % (time.perf_counter() - t, m.peak / 1e6))"); done; done
log done
