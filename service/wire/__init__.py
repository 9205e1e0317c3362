"""The contract on zenoh shared by server and client: key expressions, codec, session options."""
