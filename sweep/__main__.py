"""python -m sweep: the sweep runner (sweep.py)."""

import sys

from sweep.sweep import main

sys.exit(main())
