"""`python -m safeland` is `safeland`."""

import sys

from safeland.cli.main import main

sys.exit(main())
