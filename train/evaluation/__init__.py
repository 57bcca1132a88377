"""The one evaluator of every agent: episodes, metrics, statistics and the worker pool.

- :mod:`~train.evaluation.evaluate`: episodes of agents on a scenario, their metrics and summary;
- :mod:`~train.evaluation.stats`: bootstrap CIs, CVaR, settling times;
- :mod:`~train.evaluation.workers`: the ``spawn`` worker pool evaluations run in (``--jobs``);
- :mod:`~train.evaluation.formatting`: numbers printed against a bar.
"""

__all__: list[str] = []
