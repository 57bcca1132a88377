"""The commands above the library: ``dob`` and the workflows it runs.

- :mod:`train.io`: run folders, output locks, figures;
- :mod:`train.evaluation`: the one evaluator, its statistics and worker pool;
- the workflows: :mod:`train.training`, :mod:`train.bench`, :mod:`train.certify`,
  :mod:`train.reproduce`, :mod:`train.synth`, :mod:`train.export`;
- :mod:`train.cli`: the ``dob`` command line (argparse and printing only).
"""

__all__: list[str] = []
