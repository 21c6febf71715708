"""`python -m gcs`: the ground-station command line (gcs.cli)."""

import sys

from gcs.cli import main

sys.exit(main())
