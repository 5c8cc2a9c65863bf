"""``python -m meshmark.cli``."""

import sys

from meshmark.cli import main

sys.exit(main())
