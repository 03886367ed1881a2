#!/bin/bash
# The eighth session's convert figures (docs/convert.md, README), this checkout beside BEFORE,
# alternated. Run from this checkout. BEFORE: a checkout of the session's starting main (2886cdf);
# AV2: `admbench synth --format av2 --scenes 2000` (the default city); A: the folder of the three
# real mini archives and map_files. Each run starts in its own checkout (cd): a worker forked by
# the fork server puts the working directory first on sys.path.
. "$(dirname "$0")/bench-common.sh"
for tree in "$HERE" "$BEFORE"; do
  log bench-convert-av1 "$tree"; (cd "$tree" && $PY -m admbench bench convert --root "$A" --maps "$A"/map_files --workers 2 | sed -n 3,12p)
  log bench-convert-av2 "$tree"; (cd "$tree" && $PY -m admbench bench convert --dataset av2 --root "$AV2" --workers 2 | sed -n 3,12p)
done
for r in 1 2 3; do for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av1 viz-off round $r" "${AV1[@]}" --no-mcap-viz; done; done
for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av1 viz-on" "${AV1[@]}"; done
for r in 1 2; do for tree in "$HERE" "$BEFORE"; do e2e "$tree" "av2 viz-off round $r" --dataset av2 --root "$AV2" --no-mcap-viz; done; done
log maps-load
for tree in "$HERE" "$BEFORE"; do (cd "$tree" && $PY -c "
import time
from admbench.maps.hdmap import HDMap
best = min((lambda t: (HDMap('$A/map_files').load_all(), time.perf_counter() - t)[1])(time.perf_counter()) for _ in range(5))
print('$(basename "$tree")', 'HDMap.load_all both cities, best of 5: %.3f s' % best)"); done
log xml-paths
$PY -c "
import time
from pathlib import Path
from admbench.maps import argoverse1_xml as X, argoverse1_plain as P
fast = P.plain_columns
def best(fn): return min((lambda t: (fn(), time.perf_counter() - t)[1])(time.perf_counter()) for _ in range(7))
for city in ('MIA_10316', 'PIT_10314'):
    p = Path('$A/map_files/pruned_argoverse_%s_vector_map.xml' % city); data = p.read_bytes()
    cols_fast, cols_expat, read_fast = best(lambda: P.plain_columns(data)), best(lambda: X._collect(p, data)), best(lambda: X.read_vector_map(p))
    P.plain_columns = lambda d: None
    read_expat = best(lambda: X.read_vector_map(p))
    P.plain_columns = fast
    print(city, 'best of 7: columns expat %.3f fast %.3f s; read_vector_map expat %.3f fast %.3f s' % (cols_expat, cols_fast, read_expat, read_fast))
"
log tree-peak  # the process tree's peak RSS around the command, default shard size
for viz in --no-mcap-viz --mcap-viz; do for tree in "$HERE" "$BEFORE"; do rm -rf /tmp/bench-o; (cd "$tree" && $PY -c "
import subprocess, sys, time
from admbench.bench.convert import TreeRSS
cmd = [sys.executable, '-m', 'admbench', 'convert', '--root', '$A/forecasting_train_mini.tar.gz',
       '$A/forecasting_val_mini.tar.gz', '$A/forecasting_test_mini.tar.gz', '--maps', '$A/map_files',
       '--out', '/tmp/bench-o', '--workers', '2', '$viz']
with TreeRSS(0.05) as m:
    t = time.perf_counter(); subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print('$(basename "$tree") $viz wall %.2f s, process tree peak %.0f MB' % (time.perf_counter() - t, m.peak / 1e6))"); done; done
log done
