"""``python -m omnirt.deploy``: the ``omnirt-deploy`` command."""

import sys

from ._cli import main

sys.exit(main())
