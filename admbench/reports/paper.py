"""The ADM paper's published numbers (``../shared/reference/adm-paper.md`` section 7), shown beside
ours with ``--paper`` and always labelled as the paper's. Nothing here is ever computed."""

from __future__ import annotations

# Table I: test leaderboard (K=6); minADE / minFDE / MR / brier-minFDE
TABLE_I_SOURCE = "ADM paper, Table I (Argoverse 1 test leaderboard, K=6)"
TABLE_I = [
    {"method": "HiVT-128-checkpoints", "minADE": 0.7994, "minFDE": 1.2321, "MR": 0.1369, "brier-minFDE": 1.9010},
    {"method": "ADM (ours in the paper)", "minADE": 0.7916, "minFDE": 1.2191, "MR": 0.1409, "brier-minFDE": 1.9136},
]

# Table II: validation, K=6; ms for one agent's K=6 trajectories (device not stated)
TABLE_II_SOURCE = "ADM paper, Table II (Argoverse 1 validation, K=6; ms for one agent, device unstated)"
TABLE_II = [
    {"method": "DDPM", "steps": 1000, "minADE": 1.170, "minFDE": 2.189, "MR": 0.332, "ms": 11578.9},
    {"method": "DDIM", "steps": 50, "minADE": 1.114, "minFDE": 1.987, "MR": 0.306, "ms": 671.8},
    {"method": "DDIM", "steps": 30, "minADE": 1.156, "minFDE": 2.089, "MR": 0.326, "ms": 453.1},
    {"method": "DDIM", "steps": 20, "minADE": 1.171, "minFDE": 2.141, "MR": 0.337, "ms": 322.8},
    {"method": "DDIM", "steps": 5, "minADE": 4.395, "minFDE": 10.753, "MR": 0.730, "ms": 136.0},
    {"method": "ADM", "steps": 5, "minADE": 0.616, "minFDE": 0.875, "MR": 0.082, "ms": 136.7},
]
# the commented-out row of the paper's source; equals the released HiVT-128 training log
TABLE_II_HIVT = {"method": "HiVT-128", "steps": None, "minADE": 0.6611, "minFDE": 0.9692, "MR": 0.09203,
                 "ms": 51.33}

# Table III: trained on 20% of the training data; validation
TABLE_III_SOURCE = "ADM paper, Table III (estimator ablation, 20% of training data, validation)"
TABLE_III = [
    {"estimator": "none (DDIM from i.i.d. noise)", "params": None, "K": 6, "minADE": 1.1559, "minFDE": 2.0892,
     "MR": 0.3259},
    {"estimator": "none (DDIM from i.i.d. noise)", "params": None, "K": 20, "minADE": 0.9131, "minFDE": 1.3151,
     "MR": 0.1746},
    {"estimator": "none (DDIM from i.i.d. noise)", "params": None, "K": 40, "minADE": 0.8293, "minFDE": 1.0294,
     "MR": 0.1261},
    {"estimator": "MLP", "params": 230_000, "K": 6, "minADE": 0.7879, "minFDE": 1.3613, "MR": 0.1893},
    {"estimator": "ADM", "params": 1_600_000, "K": 6, "minADE": 0.6681, "minFDE": 0.9714, "MR": 0.0952},
]

# Fig. 4 (robustness) has no published numbers
ROBUSTNESS_NOTE = "The paper shows robustness only as a plot (Fig. 4) without numbers; nothing to show beside ours."
