"""crossdomain.transfer (see DESIGN.md)."""
