"""crossdomain.segmenters (see DESIGN.md)."""
