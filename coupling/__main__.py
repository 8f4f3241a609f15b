"""``python -m coupling`` is the ``bedload`` command."""

import sys

from coupling.tools.cli import main

sys.exit(main())
