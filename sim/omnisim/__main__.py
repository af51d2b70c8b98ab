"""``python -m omnisim`` = ``omnirt sim``."""

from .cli import main

raise SystemExit(main())
