"""``python -m evaluate``: the ``psp3-eval`` command line."""

from evaluate.cli import main

raise SystemExit(main())
