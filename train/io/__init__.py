"""Files of the commands: run folders, output locks, figures.

- :mod:`~train.io.outdir`: an output folder claimed by one process;
- :mod:`~train.io.output_lock`: the lock file behind it;
- :mod:`~train.io.figures`: PNG figures written atomically.
"""

__all__: list[str] = []
