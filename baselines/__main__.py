"""`python -m baselines` is the `odv-ilc` command line."""

from .cli import main

raise SystemExit(main())
