"""irmap."""
