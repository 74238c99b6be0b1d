"""``python -m bonemech.cli``: the ``bonemech`` program."""

import sys

from bonemech.cli import main

if __name__ == "__main__":
    sys.exit(main())
