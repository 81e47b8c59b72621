"""``python -m mcsmatch.cli``: the same as the ``mcsmatch`` command."""

import sys

from . import main

sys.exit(main())
