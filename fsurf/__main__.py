"""`python -m fsurf`: the same as the `fsurf` command."""

from fsurf.cli import main

raise SystemExit(main())
