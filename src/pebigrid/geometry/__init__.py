"""Geometric helpers: grid geometry, polygons and polylines."""
