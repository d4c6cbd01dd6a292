"""Test configuration: hypothesis runs derandomized in CI, so a CI run is reproducible.

Locally (no CI variable) hypothesis explores new random examples each run.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
