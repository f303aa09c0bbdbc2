"""`python -m escp.cli`: the `escp` command."""

import sys

from escp.cli import main

sys.exit(main())
