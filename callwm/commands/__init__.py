"""One module per ``callwm`` subcommand: ``add_arguments(parser)`` and ``run(args)``."""
