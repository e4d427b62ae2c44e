"""``python -m pebigrid``: the same as the ``pebigrid`` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
