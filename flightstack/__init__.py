"""Controllers, tasks, KPIs, the in-process closed loop, the offboard runtime and the CLI."""
