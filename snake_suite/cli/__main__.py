"""`python -m snake_suite.cli` = `snake-suite`."""

import sys

from snake_suite.cli import main

sys.exit(main())
