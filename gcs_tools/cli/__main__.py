"""``python -m gcs_tools.cli``: the same as ``heli-gcs``."""

import sys

from gcs_tools.cli import main

sys.exit(main())
