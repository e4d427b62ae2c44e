"""Layered (2.5D) grids: an areal grid extruded through layers (MRST ``makeLayeredGrid``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._deprecation import renamed
from ..errors import InvalidGridError, OptionError
from .core import Csr, Grid, read_only

__all__ = ["areal_grid", "layer_surfaces", "make_layered_grid"]


def make_layered_grid(grid_2d: Grid, layer_thickness: ArrayLike | float, *,
                      num_layers: int | None = None, z_top: float = 0.0) -> Grid:
    """Extrude a 2D grid through layers into a 3D grid of prisms (MRST ``makeLayeredGrid``).

    Parameters
    ----------
    grid_2d : Grid
        An areal (2D) grid, e.g. from :func:`pebigrid.pebi_grid_2d`.
    layer_thickness : float or (num_layers,) array_like of float [m]
        Thickness of every layer, top to bottom; a scalar with ``num_layers`` repeats it.
    num_layers : int, optional
        Number of layers when ``layer_thickness`` is a scalar.
    z_top : float [m], default 0
        Depth of the top surface.  As in MRST, the third coordinate is depth and grows
        downward: layer ``k`` spans ``z_top + sum(t[:k])`` to ``z_top + sum(t[:k+1])``.

    Returns
    -------
    Grid
        ``kind="layeredGrid"``, ``info["vertical"] == "depth"`` (writers that need the
        direction of gravity, TOUGH's BETAX, take it from there).  Cell ``k * nc + c``
        is 2D cell ``c`` in layer ``k``
        (``G.cell_layer``; ``G.cell_data["cell_2d"]`` holds ``c``; the 2D grid's own
        ``cell_data`` is repeated in every layer).  Faces: first the vertical
        faces, ``k * nf + f`` above 2D face ``f`` in layer ``k`` (they keep its
        ``face_constraint`` and ``boundary_segment``), then the horizontal faces,
        ``nl * nf + j * nc + c`` at interface ``j`` (0 = top surface, ``nl`` = bottom)
        under or over 2D cell ``c``; ``G.face_data["face_interface"]`` gives ``j`` (-1 for
        vertical faces) and their ``boundary_segment`` is ``num_sides`` (top) or
        ``num_sides + 1`` (bottom), ``num_sides = G.info["num_side_segments"]`` being one
        more than the largest 2D boundary segment.  Cells keep ``cell_constraint``;
        sites sit at their 2D site, at mid-layer depth.  Normals of horizontal faces
        point down (from ``neighbors[:, 0]`` above to ``neighbors[:, 1]`` below).

    Notes
    -----
    Prisms over a PEBI grid are orthogonal (every face is perpendicular to the line
    between the sites of its two cells), so two-point fluxes between the sites are exact
    for linear pressure fields; with equal layer thicknesses the horizontal faces are also
    on the sites' bisectors.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> G = make_layered_grid(example_grid_2d(3, 2), [1.0, 2.0])
    >>> G.num_cells, G.num_faces, round(float(G.geometry.cell_volumes.sum()), 12)
    (12, 52, 18.0)
    """
    if not isinstance(grid_2d, Grid) or grid_2d.dim != 2:
        raise InvalidGridError("make_layered_grid needs a 2D Grid")
    t = np.asarray(layer_thickness, dtype=float).reshape(-1)
    if t.size == 1 and num_layers is not None:
        if int(num_layers) < 1:
            raise OptionError(f"num_layers must be >= 1, got {num_layers!r}")
        t = np.full(int(num_layers), float(t[0]))
    elif num_layers is not None and int(num_layers) != t.size:
        raise OptionError(
            f"num_layers={num_layers} but {t.size} layer thicknesses were given")
    if t.size == 0 or not np.all(np.isfinite(t) & (t > 0)):
        raise OptionError(
            "layer_thickness must be one or more finite positive numbers, got "
            f"{layer_thickness!r}")
    if not np.isfinite(z_top):
        raise OptionError(f"z_top must be finite, got {z_top!r}")
    g = grid_2d
    nl = t.size
    n2, nf, nc = g.num_nodes, g.num_faces, g.num_cells
    z = z_top + np.concatenate([[0.0], np.cumsum(t)])
    nodes = np.column_stack([np.tile(g.nodes, (nl + 1, 1)), np.repeat(z, n2)])

    # vertical faces: (a, b) at level k -> [a_k, b_k, b_k+1, a_k+1]: right-handed normal
    # (b - a) x (+z) = [dy, -dx, 0], the 2D normal, since depth grows with the level
    fn2 = g.face_nodes.indices.reshape(-1, 2)
    lev = np.repeat(np.arange(nl), nf)[:, None] * n2
    f2 = np.tile(fn2, (nl, 1))
    vquad = np.column_stack([f2[:, 0] + lev[:, 0], f2[:, 1] + lev[:, 0],
                             f2[:, 1] + lev[:, 0] + n2, f2[:, 0] + lev[:, 0] + n2])
    nb2 = g.neighbors
    vnb = np.tile(nb2, (nl, 1))
    layer_of_vface = np.repeat(np.arange(nl), nf)
    vnb = np.where(vnb >= 0, vnb + (layer_of_vface * nc)[:, None], -1)

    # horizontal faces: the cell's node ring, counter-clockwise in (x, y): normal +z (down)
    cn = g.cell_nodes
    ring = cn.indices
    cnt = cn.counts
    owner = cn.row_of_entry
    xy = g.nodes[ring]
    nxt = np.arange(ring.size) + 1
    ends = np.cumsum(cnt)
    nxt[ends - 1] = ends - cnt
    area2 = np.bincount(owner, xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1], minlength=nc)
    if np.any(area2 < 0):  # reverse clockwise rings
        rev = area2[owner] < 0
        starts = np.repeat(ends - cnt, cnt)
        pos = np.arange(ring.size) - starts
        flipped = starts + (cnt[owner] - 1 - pos)
        ring = np.where(rev, ring[flipped], ring)
    hptr = np.concatenate([[0], np.cumsum(np.tile(cnt, nl + 1))])
    hidx = (np.tile(ring, nl + 1) + np.repeat(np.arange(nl + 1) * n2, ring.size))
    cells2 = np.arange(nc)
    above = np.concatenate([np.full(nc, -1)] + [cells2 + k * nc for k in range(nl)])
    below = np.concatenate([cells2 + k * nc for k in range(nl)] + [np.full(nc, -1)])
    hnb = np.column_stack([above, below])

    nv = nl * nf
    face_ptr = np.concatenate([np.arange(nv + 1) * 4, 4 * nv + hptr[1:]])
    face_idx = np.concatenate([vquad.ravel(), hidx])
    neighbors = np.vstack([vnb, hnb])

    # cell faces: the vertical faces of the 2D cell in its layer, then top and bottom
    cf = g.cell_faces
    ccnt = cf.counts
    layer_c = np.repeat(np.arange(nl), nc)
    cell2 = np.tile(cells2, nl)
    counts = ccnt[cell2] + 2
    vert = np.tile(cf.indices, nl) + np.repeat(np.arange(nl) * nf, cf.indices.size)
    vptr = np.concatenate([[0], np.cumsum(np.tile(ccnt, nl))])
    top = nv + layer_c * nc + cell2
    bottom = nv + (layer_c + 1) * nc + cell2
    ptr = np.concatenate([[0], np.cumsum(counts)])
    idx = np.empty(ptr[-1], np.int64)
    starts = ptr[:-1]
    pos = np.arange(vert.size) - np.repeat(vptr[:-1], np.tile(ccnt, nl))
    idx[np.repeat(starts, np.tile(ccnt, nl)) + pos] = vert
    idx[starts + ccnt[cell2]] = top
    idx[starts + ccnt[cell2] + 1] = bottom

    bseg2 = g.boundary_segment
    nsides = int(bseg2.max()) + 1 if bseg2.size and bseg2.max() >= 0 else 0
    bseg = np.concatenate([np.tile(bseg2, nl),
                           np.where(hnb[:, 0] < 0, nsides,
                                    np.where(hnb[:, 1] < 0, nsides + 1, -1))])
    fcons = np.concatenate([np.tile(g.face_constraint, nl), np.full((nl + 1) * nc, -1)])
    zmid = 0.5 * (z[:-1] + z[1:])
    sites = np.column_stack([np.tile(g.sites, (nl, 1)), np.repeat(zmid, nc)])
    info = dict(num_layers=nl, layer_thickness=t.copy(), z_top=float(z_top),
                num_side_segments=nsides, grid_2d_kind=g.kind, vertical="depth")
    info.update(_vertical_wells(g.info))
    face_interface = np.concatenate([np.full(nv, -1), np.repeat(np.arange(nl + 1), nc)])
    ccons = np.tile(g.cell_constraint, nl)
    sidx = np.tile(g.site_index, nl) + layer_c * (int(g.site_index.max()) + 1 if nc else 0)
    del vquad, hidx, vnb, hnb, vert, f2, lev
    # hand the new arrays over without the copies Grid makes of writeable input
    face_ptr, face_idx, ptr, idx, neighbors, bseg, fcons, ccons, sidx, layer_c = (
        np.ascontiguousarray(a, dtype=np.int64) for a in
        (face_ptr, face_idx, ptr, idx, neighbors, bseg, fcons, ccons, sidx, layer_c))
    nodes = np.ascontiguousarray(nodes, dtype=np.float64)
    sites = np.ascontiguousarray(sites, dtype=np.float64)
    read_only(nodes, sites, face_ptr, face_idx, ptr, idx, neighbors, bseg, fcons, ccons,
              sidx, layer_c)
    return Grid(nodes=nodes, face_nodes=Csr(face_ptr, face_idx), cell_faces=Csr(ptr, idx),
                neighbors=neighbors, sites=sites, face_constraint=fcons,
                cell_constraint=ccons, boundary_segment=bseg, site_index=sidx,
                cell_layer=layer_c, kind="layeredGrid",
                cell_data={**{k: np.tile(v, (nl,) + (1,) * (v.ndim - 1))
                              for k, v in g.cell_data.items()}, "cell_2d": cell2},
                face_data={"face_interface": face_interface}, _info=info)


def _vertical_wells(info_2d: dict) -> dict:
    """``well_paths`` (and ``well_names``) of a layered grid from its areal grid's: a point
    well becomes its ``(x, y)``, a vertical well through every layer (see
    :func:`pebigrid.well_completions`); a 2D path has no trajectory in 3D (None)."""
    paths = info_2d.get("well_paths")
    if paths is None:
        return {}
    out = []
    for path in paths:
        p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        if len(p) == 1:
            xy = p[0].copy()
            xy.flags.writeable = False
            out.append(xy)
        else:
            out.append(None)
    extra: dict = {"well_paths": tuple(out)}
    if info_2d.get("well_names") is not None:
        extra["well_names"] = tuple(info_2d["well_names"])
    return extra


def _layered_shape(G: Grid):
    """``(nl, nc, nf)`` of a complete layered grid (every layer of every column), else an
    :class:`InvalidGridError`."""
    info = G.info
    nl = info.get("num_layers")
    if G.dim != 3 or nl is None or "cell_2d" not in G.cell_data \
            or "face_interface" not in G.face_data:
        raise InvalidGridError("not a layered grid (make it with make_layered_grid)")
    nl = int(nl)
    nc, rem = divmod(G.num_cells, nl)
    nv = G.num_faces - (nl + 1) * nc
    nf, rem2 = divmod(nv, nl) if nv >= 0 else (0, 1)
    if rem or rem2 or not np.array_equal(G.cell_data["cell_2d"], np.tile(np.arange(nc), nl)):
        raise InvalidGridError(
            "the layered grid is not complete (cells were removed, e.g. by erosion): its "
            "areal grid and layer surfaces are not defined column by column")
    return nl, nc, nf


@renamed(G="grid")
def areal_grid(grid: Grid) -> Grid:
    """The 2D grid a complete layered grid was extruded from (depth shifts allowed).

    Parameters
    ----------
    grid : Grid
        From :func:`make_layered_grid`, possibly with node depths shifted
        (:func:`pebigrid.shift_depth`); not with cells removed.

    Returns
    -------
    Grid
        Nodes, faces, cells, sites and labels of the areal grid (the top layer's columns;
        its ``cell_data`` and the vertical faces' ``face_data`` are the top layer's).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> g = example_grid_2d(3, 2)
    >>> a = areal_grid(make_layered_grid(g, [1.0, 2.0]))
    >>> bool(np.array_equal(a.nodes, g.nodes)), a.num_faces == g.num_faces
    (True, True)
    """
    nl, nc, nf = _layered_shape(grid)
    n2 = grid.num_nodes // (nl + 1)
    quads = grid.face_nodes.indices[: 4 * nf].reshape(-1, 4)
    cf = grid.cell_faces
    rows = cf.row_of_entry
    keep = (rows < nc) & (cf.indices < nf)
    counts = np.bincount(rows[keep], minlength=nc)
    info = dict(grid._info)
    return Grid(nodes=grid.nodes[:n2, :2], face_nodes=Csr(np.arange(nf + 1) * 2,
                                                        quads[:, :2].ravel()),
                cell_faces=Csr(np.concatenate([[0], np.cumsum(counts)]), cf.indices[keep]),
                neighbors=grid.neighbors[:nf], sites=grid.sites[:nc, :2],
                face_constraint=grid.face_constraint[:nf],
                cell_constraint=grid.cell_constraint[:nc],
                boundary_segment=grid.boundary_segment[:nf],
                site_index=grid.site_index[:nc], kind=str(grid.info.get("grid_2d_kind", "grid")),
                cell_data={k: v[:nc] for k, v in grid.cell_data.items() if k != "cell_2d"},
                face_data={k: v[:nf] for k, v in grid.face_data.items()
                           if k != "face_interface"},
                _info=info)


@renamed(G="grid")
def layer_surfaces(grid: Grid):
    """Depths of the layer interfaces of a complete layered grid, per column.

    Returns
    -------
    (num_layers + 1, num_columns) ndarray of float [m]
        Row ``j``: the mean depth of the nodes of interface ``j`` (0 = top) over each
        column's cell (depth grows downward, as in :func:`make_layered_grid`).
    """
    nl, nc, nf = _layered_shape(grid)
    fp = grid.face_nodes.indptr
    faces = nl * nf + np.arange((nl + 1) * nc)
    cnt = fp[faces + 1] - fp[faces]
    idx = np.concatenate([grid.face_nodes.indices[fp[f]:fp[f + 1]] for f in faces]) \
        if faces.size else np.zeros(0, np.int64)
    owner = np.repeat(np.arange(faces.size), cnt)
    depth = np.bincount(owner, grid.nodes[idx, 2], minlength=faces.size) / cnt
    return depth.reshape(nl + 1, nc)
