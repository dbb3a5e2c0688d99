"""crossdomain.pipelines (see DESIGN.md)."""
