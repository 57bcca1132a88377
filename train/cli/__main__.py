"""``python -m train.cli``: the ``dob`` command line."""

import sys

from train.cli import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
