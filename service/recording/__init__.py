"""MCAP recordings: the crash-safe writer and tolerant reader, restart from a recording."""
