"""The daemon: one engine per map, its worker lanes, the zenoh handlers."""
