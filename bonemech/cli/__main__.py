"""``python -m bonemech.cli``: the ``bonemech`` program."""

import sys

from bonemech.cli import main

sys.exit(main())
