"""`python -m tirelay.cli ...`: the same as the `tirelay` command (sweep workers start this way)."""

import sys

from tirelay.cli import main

sys.exit(main())
