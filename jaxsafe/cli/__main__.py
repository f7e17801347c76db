"""``python -m jaxsafe.cli ...``: the same as the ``jaxsafe`` command."""

import sys

from jaxsafe.cli import main

sys.exit(main())
