"""``dob reproduce``: every number of the paper beside ours (:mod:`~train.reproduce.paper`)."""

__all__: list[str] = []
