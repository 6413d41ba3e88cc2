"""``python -m paperlib.deploy``: see :mod:`paperlib.deploy.cli`."""

from paperlib.deploy.cli import main

raise SystemExit(main())
