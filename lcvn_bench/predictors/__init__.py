"""Predictors: the interface every baseline and reference model implements, and the runner.

- ``interface``: what a predictor sees of an episode (``EpisodeInput``, its ``ImaginationTask``) and
  returns (``Prediction``), and the ``Predictor`` base class;
- ``registry``: ``@register`` and ``create_predictor(name, options)``;
- ``options``: config dataclasses from ``--option KEY=VALUE`` strings;
- ``training_set``: ``load_training``, the training split as poses, actions and instructions;
- ``runner``: ``run_predictor``, one predictor over a split into a predictions file.

The baselines themselves are in ``lcvn_bench.baselines``, the reference models in
``lcvn_bench.models``.
"""
