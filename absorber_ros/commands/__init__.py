"""Further `absorber` subcommands: each module here has `register(subparsers)`."""
