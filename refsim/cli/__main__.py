"""``python -m refsim.cli``: the same as the ``refsim`` command."""
import sys

from . import main

sys.exit(main())
