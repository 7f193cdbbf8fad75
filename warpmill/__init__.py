"""warpmill: DEM engine for tumbling ball mills."""
