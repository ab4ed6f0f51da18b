"""LiDAR encoders producing a Cartesian BEV map ``[B, C, ny, nx]``."""
