"""`python -m baselines` is the `odv-ilc` command line (`baselines.entry`)."""

from .entry import main

raise SystemExit(main())
