"""``python -m mcsmatch``: the same as the ``mcsmatch`` command (and ``python -m mcsmatch.cli``)."""

import sys

from .cli import main

if __name__ == "__main__":  # importing this module (API docs, tools) must not run the command
    sys.exit(main())
