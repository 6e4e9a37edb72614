"""etswarm.scenarios — scenario library, runner, reports, plots, dashboard and the CLI."""
