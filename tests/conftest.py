"""Suite-wide settings.

Hypothesis draws its examples from a fixed seed here, so a fresh clone runs the same cases on
every machine and every day (issue 15): a property failure is then reproducible, never a
surprise of one CI run. Exploring with fresh random examples is a deliberate act:
``HYPOTHESIS_PROFILE=explore .venv/bin/python -m pytest tests/vision``.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("suite", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "suite"))
