"""crossdomain.refine (see DESIGN.md)."""
