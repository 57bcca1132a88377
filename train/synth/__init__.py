"""``dob synth``: the observer gain synthesis, its tables, files and figures (:mod:`~train.synth.workflow`)."""

__all__: list[str] = []
