"""The `workcell` command and its subcommands."""
