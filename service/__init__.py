"""The shell around planner_core: command line, figures, benchmarks (and later the daemon and recorder)."""
