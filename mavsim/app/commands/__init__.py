"""The ``mavsim`` subcommands, a module per command group."""
