"""``python -m stcmot.cli``: the ``stcmot`` command."""

import sys

from stcmot.cli import main

sys.exit(main())
