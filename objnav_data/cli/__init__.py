"""Sub-commands of `objnav-data` (one module per verb: `add_parser(sub)` and `run(args)`), its entry point `main`, and `objnav-record` (`record`)."""
