"""What people look at: rerun logging, Foxglove messages, figures, the text summary."""
