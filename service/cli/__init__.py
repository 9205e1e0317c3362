"""The `splinenav` command."""
