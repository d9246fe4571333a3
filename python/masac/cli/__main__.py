"""``python -m masac.cli``: the ``masac`` command."""

import sys

from masac.cli import main

sys.exit(main())
