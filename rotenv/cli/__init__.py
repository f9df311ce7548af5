"""``rotenv`` on the command line: :mod:`rotenv.cli.main` (parser and dispatch), :mod:`rotenv.cli.args`
(argument types), :mod:`rotenv.cli.byo` and :mod:`rotenv.cli.frames` (their subcommands)."""
