"""baselines: tuners of the LSI²-ILC (the paper's rules, heuristics, design procedure, learned
schedules), the paper reproduction, and the command line `odv-ilc` that runs them."""
