"""Geometry of the Mesh Style GOP over plain arrays (numpy/scipy; never imports pxr)."""
