"""`python -m safeland` is `safeland`."""

import sys

from .cli import main

sys.exit(main())
