"""`python -m cadloc.service.cli`: the same as the `cadloc` command."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
