"""`python -m bench`: the same as `fsurf bench`."""

from bench.runner import main

raise SystemExit(main())
