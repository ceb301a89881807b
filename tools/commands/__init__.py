"""One module per `gidrmbo` sub-command; each defines `register(subparsers)`."""
