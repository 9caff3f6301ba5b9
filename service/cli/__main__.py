"""`python -m nutmon.service.cli`: the `nutmon` command."""

import sys

from nutmon.service.cli.main import main

sys.exit(main())
