"""World and exact validity: circles, compound obstacles, clearance, the exact check."""
