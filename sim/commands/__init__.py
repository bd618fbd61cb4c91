"""``catheter-sim`` subcommands (each module: ``configure(parser)`` and ``run(args) -> int``)."""
