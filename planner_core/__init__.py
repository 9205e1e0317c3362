"""The algorithms of splinenav, pure: numpy arrays and plain data in, results out, no I/O."""
