"""Geometry and colours the overlay, the legend and the heatmap draw (numpy only, so
that they are tested without a GPU)."""
