"""Inference: the only room where a model meets framed scenes.

Evaluation, the tables, the renderer, the submission writer, training validation and the
benchmarks all forecast through here, so sampler options, frames and mode order are decided once.
Import from the submodules (this package imports nothing, so reading options stays free of torch):

- :mod:`.options`: :class:`SamplerOptions` (K, sampler, steps) and :class:`PredictOptions`;
- :mod:`.forecast`: one batch through ``model.predict`` into the scene or city frame;
- :mod:`.predict`: many scenes (with optional history noise) into :class:`Predictions`;
- :mod:`.timing`: latency of the same call;
- :mod:`.load`: a checkpoint or a baseline by name.
"""
