"""crossdomain.parallel (see DESIGN.md)."""
