"""``python -m delens``: the command line."""

import sys

from delens.cli import main

sys.exit(main())
