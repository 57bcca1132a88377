"""``dob bench``: every registered agent on one suite, and its report.

- :mod:`~train.bench.config`: the suite (YAML) and its runs;
- :mod:`~train.bench.row`, :mod:`~train.bench.pool`, :mod:`~train.bench.run`: the
  evaluations (one row, in workers, the whole suite), :mod:`~train.bench.journal` their
  journal (``--resume``);
- :mod:`~train.bench.certificates`: each agent's certificate cells;
- :mod:`~train.bench.summary`, :mod:`~train.bench.headline`, :mod:`~train.bench.aggregates`
  (and its reference, :mod:`~train.bench.aggregates_reference`): what the report says;
- :mod:`~train.bench.figures`, :mod:`~train.bench.html`, :mod:`~train.bench.report`: the
  files it writes.
"""

__all__: list[str] = []
