"""crossdomain.synthetic (see DESIGN.md)."""
