"""Benchmarks (``admbench bench NAME``): one module per benchmark, each exporting ``command``.

Every benchmark prints the machine beside its figures and a baseline measured in the same run.
"""

# name -> module holding a click command called ``command``
BENCHMARKS: dict[str, str] = {
    "synth": "admbench.bench.synth",
    "convert": "admbench.bench.convert",
    "loader": "admbench.bench.loader",
    "inference": "admbench.bench.inference",
    "train": "admbench.bench.train",
    "samplers": "admbench.bench.samplers",
    "gpu": "admbench.bench.gpu",
    "eval": "admbench.bench.eval",
    "all": "admbench.bench.suite",
}
