"""Label transfer: per-view visibility, label lookup and multi-view voting."""
