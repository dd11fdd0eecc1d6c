"""``python -m mpcbench.cli``: the ``mpcbench`` command."""

import sys

from mpcbench.cli import main

sys.exit(main())
