"""Every figure, drawn on matplotlib's Figure API (no pyplot state, no backend change)."""
