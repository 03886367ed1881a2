#!/usr/bin/env bash
# The real-mini fast-samplers study exactly as it was run; resumable (rerun continues every step).
# Paths are relative to the checkout root; the real data is ../shared/data/argoverse1 (never copied in).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
W=work/rmfast S=work/rmfast/shards
mkdir -p $W
[ -f $S/manifest.json ] || admbench convert --root ../shared/data/argoverse1 --maps ../shared/data/argoverse1/map_files \
  --out $S --split train,val,test --format parquet --no-mcap-viz
# the real-mini profile's model sizes (admbench/pipeline/profiles.py REAL.adm_config / hivt_config)
cat > $W/adm.toml <<'TOML'
[model]
hidden = 32
num_heads = 4
num_temporal_layers = 2
num_global_layers = 1
dropout = 0.0
denoiser_layers = 2
denoiser_heads = 4
estimator_enc_width = 64
estimator_dec_width = 128
mlp_estimator_width = 48
TOML
cat > $W/hivt.toml <<'TOML'
[model]
hidden = 32
num_heads = 4
num_temporal_layers = 2
num_global_layers = 1
dropout = 0.0
TOML
T="--num-threads 1 --device cpu --val-split none --batch-size 16 --seed 2022 --checkpoint-every 50 --no-progress --resume"
admbench train --stage 1 --model adm --config $W/adm.toml --shards $S --out $W/runs/adm --epochs 2 --lr 1e-3 $T
admbench train --stage 2 --from $W/runs/adm/stage1.pt --shards $S --epochs 1 --max-steps 80 --lr 5e-3 $T
admbench train --stage 1 --model hivt --config $W/hivt.toml --shards $S --out $W/runs/hivt --epochs 2 --lr 5e-3 $T
admbench train --stage distill --from $W/runs/adm/stage1.pt --shards $S --epochs 1 --max-steps 80 --lr 5e-3 $T
echo trained
admbench table fast-samplers --stage1 $W/runs/adm/stage1.pt --stage2 $W/runs/adm/stage2.pt --hivt $W/runs/hivt/stage1.pt \
  --student $W/runs/adm-student/stage2.pt --nfes 1,2,5,10 --seeds 2022,2023,2024 --timing-scenes 10 --warmup 2 \
  --shards $S --split val --max-scenes 100 --device cpu --paper --out reports/real-mini-fast-samplers
echo tabled
