"""``python -m mcsmatch.cli``: the same as the ``mcsmatch`` command."""

import sys

from . import main

if __name__ == "__main__":  # importing this module (API docs, tools) must not run the command
    sys.exit(main())
