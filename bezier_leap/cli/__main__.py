"""``python -m bezier_leap.cli ...``: the same as the ``bezier_leap`` command."""
import sys

from bezier_leap.cli import main

sys.exit(main())
