"""plot_grid and save_grid_png, tested by inspecting artists, not pixels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import pebigrid

from pebigrid import PebigridError
from pebigrid.plot import plot_grid, save_grid_png  # imports matplotlib lazily
from pebigrid.builders.cartesian import cartesian_grid_2d, cartesian_grid_3d

mpl = pytest.importorskip("matplotlib")


def to_rgba(color):
    from matplotlib.colors import to_rgba

    return to_rgba(color)


def new_figure():
    """A Figure outside pyplot."""
    from matplotlib.figure import Figure

    return Figure()


def labelled_grid():
    g = cartesian_grid_2d((5, 4), (5.0, 4.0), (1e6, 2e6))
    fc = np.full(g.num_faces, -1)
    x = g.geometry.face_centroids - (1e6, 2e6)
    fc[np.isclose(x[:, 0], 2.0)] = 0
    fc[np.isclose(x[:, 1], 3.0)] = 1
    cc = np.full(g.num_cells, -1)
    cc[[6, 12, 18]] = 0
    return dataclasses.replace(g, face_constraint=fc, cell_constraint=cc)


def collection(ax, label):
    found = [c for c in ax.collections if c.get_label() == label]
    assert len(found) == 1, [c.get_label() for c in ax.collections]
    return found[0]


def new_axes():
    return new_figure().add_subplot()


def test_artists_match_the_grid():
    g = labelled_grid()
    ax = plot_grid(g, new_axes())
    cells = collection(ax, "cells")
    assert len(cells.get_paths()) == g.num_cells
    on = g.face_constraint >= 0
    faces = collection(ax, "faces")
    constraints = collection(ax, "face_constraints")
    assert len(constraints.get_segments()) == on.sum() == 4 + 5
    assert len(faces.get_segments()) == g.num_faces - on.sum()
    assert constraints.get_linewidths()[0] > faces.get_linewidths()[0]
    # the highlighted segments are exactly the constraint faces
    want = np.sort(g.geometry.face_centroids[on], axis=0)
    got = np.sort(np.array([s.mean(axis=0) for s in constraints.get_segments()]), axis=0)
    np.testing.assert_allclose(got, want)
    # polygons are the cells' corners
    for c in (0, 7, g.num_cells - 1):
        np.testing.assert_array_equal(cells.get_paths()[c].vertices[:4],
                                      g.nodes[g.cell_nodes.row(c)])
    assert ax.get_aspect() == 1.0
    lo, hi = g.nodes.min(axis=0), g.nodes.max(axis=0)
    assert ax.get_xlim()[0] < lo[0] and ax.get_xlim()[1] > hi[0]
    assert ax.get_ylim()[0] < lo[1] and ax.get_ylim()[1] > hi[1]


def test_well_cells_are_filled_in_well_color():
    g = labelled_grid()
    ax = plot_grid(g, new_axes(), face_color="white", well_color="tab:green",
                   constraint_color="black")
    colors = collection(ax, "cells").get_facecolor()
    assert colors.shape == (g.num_cells, 4)
    wells = g.cell_constraint >= 0
    np.testing.assert_allclose(colors[wells], [to_rgba("tab:green")] * wells.sum())
    np.testing.assert_allclose(colors[~wells], [to_rgba("white")] * (~wells).sum())
    np.testing.assert_allclose(collection(ax, "face_constraints").get_colors()[0],
                               to_rgba("black"))


def test_cell_values_with_colorbar():
    g = labelled_grid()
    values = np.arange(g.num_cells, dtype=float)
    values[3] = np.nan
    fig = new_figure()
    ax = plot_grid(g, fig.add_subplot(), cell_values=values, cmap="viridis", title="x")
    cells = collection(ax, "cells")
    np.testing.assert_array_equal(cells.get_array().filled(-1)[:3], values[:3])
    assert cells.get_array().mask[3]
    assert cells.get_cmap().name == "viridis"
    assert len(fig.axes) == 2  # the colorbar
    wells = collection(ax, "cell_constraints")
    assert len(wells.get_paths()) == (g.cell_constraint >= 0).sum()
    assert ax.get_title() == "x"


def test_cell_values_without_colorbar():
    g = labelled_grid()
    fig = new_figure()
    plot_grid(g, fig.add_subplot(), cell_values=np.ones(g.num_cells), colorbar=False)
    assert len(fig.axes) == 1


def test_cell_values_of_wrong_length():
    g = labelled_grid()
    with pytest.raises(PebigridError, match=f"one value per cell \\({g.num_cells}\\), got 3"):
        plot_grid(g, new_axes(), cell_values=[1.0, 2.0, 3.0])


def test_show_sites():
    g = labelled_grid()
    g = dataclasses.replace(g, sites=np.where(np.arange(g.num_cells)[:, None] == 0, np.nan,
                                              g.sites))
    ax = plot_grid(g, new_axes(), show_sites=True)
    sites = collection(ax, "sites")
    np.testing.assert_array_equal(sites.get_offsets(), g.sites[1:])
    assert "sites" not in [c.get_label() for c in plot_grid(g, new_axes()).collections]


def test_grid_without_constraints_has_empty_highlight():
    g = cartesian_grid_2d((2, 3), (1.0, 1.0))
    ax = plot_grid(g, new_axes())
    assert len(collection(ax, "face_constraints").get_segments()) == 0
    assert len(collection(ax, "faces").get_segments()) == g.num_faces


def test_a_3d_grid_is_drawn_by_plot_grid_3d(tmp_path):
    from matplotlib.figure import Figure

    G = cartesian_grid_3d((2, 2, 2), (1.0, 1.0, 1.0))
    ax = plot_grid(G, Figure().add_subplot(projection="3d"), title="box")
    assert ax.name == "3d" and ax.get_title() == "box"
    with pytest.raises(pebigrid.OptionError, match="cell_values draw 2D grids only"):
        plot_grid(G, cell_values=np.ones(G.num_cells))
    pebigrid.save_grid_png(G, tmp_path / "g.png")
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(TypeError, match="expects a pebigrid.Grid"):
        plot_grid(np.zeros((3, 2)))


def test_default_axes_uses_pyplot():
    import matplotlib.pyplot as plt

    ax = plot_grid(labelled_grid())
    try:
        assert ax.figure in [plt.figure(n) for n in plt.get_fignums()]
    finally:
        plt.close(ax.figure)


def test_save_grid_png_is_headless_and_leaves_pyplot_alone(tmp_path):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    backend = mpl.get_backend()
    path = tmp_path / "grid.png"
    save_grid_png(labelled_grid(), path, dpi=50, show_sites=True, title="grid")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == before
    assert mpl.get_backend() == backend
    save_grid_png(labelled_grid(), str(tmp_path / "values.png"), dpi=50,
                  cell_values=np.arange(20.0))
    assert (tmp_path / "values.png").stat().st_size > 0


def test_pictures_label_axes_legend_colorbar_and_keep_map_coordinates_plain(tmp_path):
    """Axis labels with units, a legend for faults and wells, a colorbar label, no
    "+5.4e6" offset on map coordinates, and a figure as tall as the domain asks."""
    from matplotlib.figure import Figure

    x0, y0 = 512_000.0, 5_403_000.0
    G = pebigrid.pebi_grid_2d(200.0, boundary=[[x0, y0], [x0 + 2000, y0],
                                               [x0 + 2000, y0 + 6000], [x0, y0 + 6000]],
                              face_constraints=[[[x0 + 300, y0 + 500],
                                                 [x0 + 1700, y0 + 5000]]],
                              cell_constraints=[[x0 + 1500, y0 + 1000]])
    fig = Figure()
    ax = plot_grid(G, fig.add_subplot(), cell_values=G.geometry.cell_volumes,
                   value_label="area [m^2]")
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["faults", "well cells"]
    assert fig.axes[-1].get_ylabel() == "area [m^2]"  # the colorbar
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    assert ax.xaxis.get_offset_text().get_text() == ""
    assert ax.yaxis.get_offset_text().get_text() == ""
    assert any(t.get_text().startswith("540") for t in ax.get_yticklabels())
    from pebigrid.plot.plot_2d import _figure_size

    w, h = _figure_size(G)
    assert h > w  # a tall domain, a tall picture
    no_labels = plot_grid(pebigrid.cartesian_grid_2d((2, 2), (1.0, 1.0)),
                          Figure().add_subplot())
    assert no_labels.get_legend() is None  # nothing to explain
