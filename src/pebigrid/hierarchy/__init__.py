"""The 0D-3D PEBI-conformity hierarchy, one module per level (see
:mod:`pebigrid.hierarchy_3d`, which gathers the public names)."""
