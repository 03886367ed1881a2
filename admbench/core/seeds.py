"""The one default seed: training's initialisation, shuffling and noise, the samplers' generator,
the tables, the benchmarks and the pipeline's profiles all start from it unless told otherwise, so
that one run's figures can be reproduced by another without naming a seed."""

DEFAULT_SEED: int = 2022
