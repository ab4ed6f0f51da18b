"""BEV grids, camera ray tables and frustum geometry."""
