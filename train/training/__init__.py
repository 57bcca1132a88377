"""Training of the learned agents: SB3 runs, checkpoints, learning curves and tuning.

- :mod:`~train.training.run`: ``dob train`` (a run folder from a config);
- :mod:`~train.training.checkpoint`: checkpoints and resuming;
- :mod:`~train.training.learning_curve`: the run's learning-curve PNG;
- :mod:`~train.training.tune`: Optuna studies of an agent's hyperparameters;
- :mod:`~train.training.tune_gain`: CMA-ES of one observer pole set (the ``cmaes`` agent).
"""

__all__: list[str] = []
