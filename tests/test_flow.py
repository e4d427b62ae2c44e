"""pebigrid.connections (two-point transmissibilities, boundary faces) and
pebigrid.well_completions (completion tables, Peaceman's index as MRST's addWell), on
real geometry: Example 1.3's faults with Fig. 1.12's wells, the 1.6.6 geothermal outline
with its eight wells (areal and layered), a 3D composite grid with a fault and a well."""

from __future__ import annotations

import functools
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import shapely

import pebigrid
from pebigrid.errors import InvalidGeometryError, InvalidGridError, OptionError
from pebigrid.flow import peaceman_well_index, permeability_tensors, write_completions_csv

EX13 = [np.array([[0.2, 0.2], [0.7, 0.05]]), np.array([[0.2, 0.05], [0.7, 0.2]]),
        np.array([[0.1, 0.4], [0.6, 0.6]]), np.array([[0.1, 0.7], [0.45, 0.7], [0.55, 0.3]])]
WELLS = [np.array([[0.1, 0.6], [0.2, 0.6], [0.3, 0.5], [0.4, 0.3]]), np.array([[0.8, 0.8]])]
ROOT = Path(__file__).resolve().parents[1]


def _quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **k)


@functools.lru_cache(maxsize=None)
def fig112():
    """Example 1.3's faults with Fig. 1.12's wells, in map coordinates (x 1e3 + offset)."""
    scale, shift = 1000.0, np.array([4.5e5, 6.2e6])
    return _quiet(pebigrid.pebi_grid_2d, 0.06 * scale, (scale, scale),
                  origin=tuple(shift), face_constraints=[f * scale + shift for f in EX13],
                  cell_constraints=[w * scale + shift for w in WELLS])


@functools.lru_cache(maxsize=None)
def geothermal():
    from pebigrid.cases.casefile import build_case, load_case

    return build_case(load_case(ROOT / "examples" / "geothermal_1_6_6.toml"))


@functools.lru_cache(maxsize=None)
def composite_3d():
    fault = np.array([[0.5, 0.0, 0.0], [0.6, 1.0, 0.0], [0.6, 1.0, 1.0], [0.5, 0.0, 1.0]])
    well = np.array([[0.2, 0.3, 0.15], [0.25, 0.5, 0.5], [0.3, 0.7, 0.85]])
    return _quiet(pebigrid.composite_pebi_grid_3d, 0.125, (1, 1, 1),
                  face_constraints=[fault], cell_constraints=[well])


def _tpfa_solve(grid, conn, p_exact):
    """The two-point solve of the connections docstring, Dirichlet on every boundary face
    at the foot of the perpendicular from the site."""
    b, n, t = conn.boundary, grid.num_cells, conn.transmissibilities
    i, j = conn.cells.T
    a = sp.csr_matrix((np.r_[t, t, -t, -t], (np.r_[i, j, i, j], np.r_[i, j, j, i])),
                      shape=(n, n)) + sp.diags(np.bincount(b.cells, b.transmissibilities, n))
    q = np.bincount(b.cells, b.transmissibilities * p_exact(b.points), n)
    return spla.spsolve(a.tocsc(), q)


# --------------------------------------------------------------------------- connections
@pytest.mark.parametrize("name", ["fig112", "geothermal", "layered", "composite_3d"])
def test_transmissibilities_reproduce_a_linear_pressure(name):
    grid = {"fig112": fig112, "geothermal": geothermal, "composite_3d": composite_3d,
            "layered": lambda: pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0])
            }[name]()
    conn = pebigrid.connections(grid, permeability=2.5e-13)
    grad = np.array([1.0, 0.37, 0.23][:grid.dim]) * 1e3
    origin = grid.nodes.min(axis=0)

    def p_exact(x):
        return 2e7 + (x - origin) @ grad

    p = _tpfa_solve(grid, conn, p_exact)
    span = np.ptp(p_exact(grid.sites))
    assert np.abs(p - p_exact(grid.sites)).max() / span < 1e-9
    # the fault faces are the connections across faults
    assert np.array_equal(conn.fault, grid.face_constraint[conn.faces])


def test_centroid_transmissibilities_are_not_exact_on_fault_cells():
    grid = fig112()
    conn = pebigrid.connections(grid, centers="centroids")
    p = _tpfa_solve(grid, conn, lambda x: x @ [1.0, 0.37])
    exact = grid.geometry.cell_centroids @ [1.0, 0.37]
    assert np.abs(p - exact).max() / np.ptp(exact) > 1e-6


def test_boundary_faces_close_the_domain_and_carry_the_labels():
    grid = geothermal()
    b = pebigrid.connections(grid, thickness=7.0).boundary
    assert np.array_equal(b.segment, grid.boundary_segment[b.faces])
    assert (b.segment >= 0).all()
    from pebigrid.cases.casefile import load_case

    outline = shapely.Polygon(load_case(ROOT / "examples" / "geothermal_1_6_6.toml")
                              .boundary).length
    assert b.areas.sum() == pytest.approx(7.0 * outline, rel=1e-9)
    # divergence theorem: sum A n = 0 and sum A n.x = dim * volume
    assert np.abs((b.areas[:, None] * b.normals).sum(axis=0)).max() < 1e-9 * b.areas.sum()
    vol = 7.0 * grid.geometry.cell_volumes.sum()
    flux = (b.areas * np.einsum("ij,ij->i", b.normals, b.face_centers - grid.nodes.mean(0)))
    assert flux.sum() == pytest.approx(2 * vol, rel=1e-12)
    assert (b.distances > 0).all() and np.isfinite(b.transmissibilities).all()
    # the boundary points lie on the face lines
    off = np.einsum("ij,ij->i", b.points - b.face_centers, b.normals)
    assert np.abs(off).max() < 1e-9 * np.ptp(grid.nodes)


def test_transmissibility_is_harmonic_and_takes_tensors():
    grid = pebigrid.cartesian_grid_2d((2, 1), (2.0, 1.0))
    c = pebigrid.connections(grid, permeability=[1.0, 3.0], thickness=2.0)
    assert c.half_transmissibilities.tolist() == [[4.0, 12.0]]
    assert c.transmissibilities.tolist() == [3.0]
    # a diagonal tensor: only kx acts across a face normal to x
    c = pebigrid.connections(grid, permeability=[[5.0, 1.0], [5.0, 100.0]])
    assert c.transmissibilities.tolist() == [5.0]
    k = permeability_tensors(grid, [[2.0, 1.0], [1.0, 2.0]])
    assert k.shape == (2, 2, 2) and k[0, 0].tolist() == [2.0, 0.0]  # per-cell diagonals


@pytest.mark.parametrize("perm, match", [
    (-1.0, "positive"), ([1.0, 2.0, 3.0], "shape"), (np.nan, "finite"),
    ([[[1.0, 2.0], [0.0, 1.0]]] * 2, "symmetric"), ("x", "numbers")])
def test_bad_permeability_is_named(perm, match):
    grid = pebigrid.cartesian_grid_2d((2, 1), (2.0, 1.0))
    with pytest.raises(OptionError, match=match):
        pebigrid.connections(grid, permeability=perm)


# --------------------------------------------------------------------------- wells
def test_completions_follow_the_well_paths_in_order():
    grid = fig112()
    w0, w1 = pebigrid.well_completions(grid, permeability=1e-13)
    path = grid.info["well_paths"][0]
    assert w0.lengths.sum() == pytest.approx(shapely.LineString(path).length, rel=1e-12)
    assert (np.diff(w0.depth_from) > 0).all() and (w0.depth_to > w0.depth_from).all()
    # the cells the builder traced along the path are the ones perforated
    traced = set(np.flatnonzero(grid.cell_constraint == 0))
    assert len(traced & set(w0.cells.tolist())) >= 0.8 * len(traced)
    assert np.allclose(np.linalg.norm(w0.directions, axis=1), 1.0)
    # the point well: one cell, the one holding the point
    assert w1.cells.size == 1 and w1.lengths.tolist() == [0.0]
    cn = grid.cell_nodes
    c = int(w1.cells[0])
    poly = shapely.Polygon(grid.nodes[cn.indices[cn.indptr[c]:cn.indptr[c + 1]]])
    assert poly.covers(shapely.Point(grid.info["well_paths"][1][0]))
    # the names default to W1, W2
    assert (w0.name, w1.name) == ("W1", "W2")


def test_well_index_is_peaceman_on_a_box_cell():
    k, dx, dy, dz = 2e-13, 20.0, 10.0, 5.0
    wi = peaceman_well_index([[dx, dy, dz]], [[k, k, k]], [[0, 0, dz]], radius=0.1)
    re = 0.28 * np.hypot(dx, dy) / 2
    assert wi[0] == pytest.approx(2 * np.pi * k * dz / np.log(re / 0.1), rel=1e-14)
    grid = pebigrid.cartesian_grid_3d((3, 3, 1), (3 * dx, 3 * dy, dz))
    w, = pebigrid.well_completions(grid, [(1.5 * dx, 1.5 * dy)], permeability=k)
    assert w.cells.tolist() == [4] and w.well_index[0] == pytest.approx(wi[0], rel=1e-14)


def test_layered_grid_wells_are_vertical_through_every_layer():
    grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0])
    ws = pebigrid.well_completions(grid, permeability=1e-13)
    assert [w.name for w in ws] == [f"well {i}" for i in range(8)]
    areal = pebigrid.well_completions(geothermal(), permeability=1e-13)
    for w, a in zip(ws, areal):
        assert w.lengths.tolist() == pytest.approx([5.0, 12.0, 3.0], rel=1e-12)
        assert (grid.cell_data["cell_2d"][w.cells] == a.cells[0]).all()
        # 3D index of a vertical completion = areal (unit thickness) index x its height
        assert w.well_index == pytest.approx(a.well_index[0] * np.array([5.0, 12.0, 3.0]),
                                             rel=1e-12)


def test_deviated_well_in_3d_composite_grid():
    grid = composite_3d()
    w, = pebigrid.well_completions(grid, permeability=1e-13, radius=0.01)
    path = grid.info["well_paths"][0]
    assert w.lengths.sum() == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum(),
                                            rel=1e-9)
    assert set(grid.info["well_cells"][0].tolist()) <= set(w.cells.tolist())
    assert np.all(w.segments >= 0) and np.all(w.well_index > 0)


def test_completions_csv(tmp_path):
    grid = fig112()
    ws = pebigrid.well_completions(grid, names=["inj", "prod"])
    write_completions_csv(ws, tmp_path / "w.csv", grid)
    rows = (tmp_path / "w.csv").read_text().splitlines()
    assert rows[0].startswith("well,cell,depth_from") and len(rows) == 1 + sum(
        w.num_completions for w in ws)
    assert rows[1].split(",")[0] == "inj"
    assert int(rows[1].split(",")[1]) == ws[0].cells[0]


def test_well_errors_are_named():
    g2 = pebigrid.cartesian_grid_2d((3, 3), (3.0, 3.0))
    with pytest.raises(InvalidGridError, match="records no well paths"):
        pebigrid.well_completions(g2)
    with pytest.raises(InvalidGeometryError, match="2D points"):
        pebigrid.well_completions(g2, [np.zeros((2, 3))])
    with pytest.raises(OptionError, match="well 'W1', cell 4: the well index is not pos"):
        pebigrid.well_completions(g2, [[1.5, 1.5]], radius=5.0)
    with pytest.raises(OptionError, match="names"):
        pebigrid.well_completions(g2, [[1.5, 1.5]], names=["a", "b"])
    g3 = pebigrid.cartesian_grid_3d((2, 2, 2), (2.0, 2.0, 2.0))
    with pytest.raises(InvalidGeometryError, match="single point in a 3D grid"):
        pebigrid.well_completions(g3, [[1.0, 1.0, 1.0]])
    layered = pebigrid.make_layered_grid(fig112(), [10.0])
    with pytest.raises(InvalidGeometryError, match="no path in this grid"):
        pebigrid.well_completions(layered)  # Fig. 1.12's first well is a 2D path


def test_mat_file_holds_wells_and_rock(tmp_path):
    from scipy.io import loadmat

    grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0])
    pebigrid.write(grid, tmp_path / "g.mat", wells=True, permeability=1e-13)
    m = loadmat(tmp_path / "g.mat")
    assert m["W"].shape == (8, 1) and m["rock"]["perm"][0, 0].shape == (grid.num_cells, 1)
    ws = pebigrid.well_completions(grid, permeability=1e-13)
    w = m["W"][3, 0]
    assert w["cells"].ravel().tolist() == (ws[3].cells + 1).tolist()
    assert w["WI"].ravel().tolist() == ws[3].well_index.tolist()
    assert str(w["name"][0]) == "well 3" and str(w["type"][0]) == "bhp"


# --------------------------------------------------------------------------- MRST
def _octave(script: str, tmp_path: Path) -> str:
    if shutil.which("octave-cli") is None or not Path("/tmp/mrst-src/startup.m").exists():
        pytest.skip("GNU Octave with MRST (../shared/tools/mrst-octave.sh setup) not here")
    f = tmp_path / "check.m"
    f.write_text("more off; warning('off', 'all');\nrun('/tmp/mrst-src/startup.m');\n"
                 "addpath(genpath('/tmp/mrst-src/solvers/incomp'));\n" + script)
    return subprocess.run(["octave-cli", str(f)], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path).stdout


@pytest.mark.parametrize("layered", [False, True])
def test_mrst_addwell_gives_our_well_index_and_incomp_tpfa_runs(layered, tmp_path):
    """Real MRST: addWell on the cells we list, with our segments, gives our index to
    round-off; incompTPFA runs with the W we wrote (injectors at 2 bar over producers)."""
    from scipy.io import savemat

    grid = geothermal()
    if layered:
        grid = pebigrid.make_layered_grid(grid, [10.0, 5.0, 20.0])
    perm = np.tile([1e-13, 2e-13, 5e-14][:grid.dim], (grid.num_cells, 1))
    ws = pebigrid.well_completions(grid, permeability=perm)
    pebigrid.write(grid, tmp_path / "g.mat", wells=ws, permeability=perm)
    segs = np.empty((len(ws), 1), dtype=object)
    for k, w in enumerate(ws):
        segs[k, 0] = w.segments if layered else np.zeros((0, 0))
    savemat(tmp_path / "segs.mat", {"segs": segs})
    out = _octave("""
load('g.mat'); load('segs.mat');
G = computeGeometry(G); rock = makeRock(G, rock.perm, 1);
for k = 1:numel(W)
  if isempty(segs{k})
    W2 = addWell([], G, rock, W(k).cells, 'Radius', W(k).r(1));
  else
    W2 = addWell([], G, rock, W(k).cells, 'Radius', W(k).r(1), 'lineSegments', segs{k});
  end
  printf('WI %d %.3e\\n', k, max(abs(W2.WI - W(k).WI) ./ W2.WI));
  W(k).val = 1e5 * (1 + 2 * (k <= 4));
end
fluid = initSingleFluid('mu', 1e-3, 'rho', 1000);
state = incompTPFA(initResSol(G, 0), G, computeTrans(G, rock), fluid, 'wells', W);
printf('rates %.6e %.6e\\n', sum(state.wellSol(1).flux), sum(state.wellSol(5).flux));
q = 0; for k = 1:numel(W), q = q + sum(state.wellSol(k).flux); end
printf('balance %.3e\\n', abs(q) / abs(sum(state.wellSol(1).flux)));
""", tmp_path)
    errs = [float(line.split()[2]) for line in out.splitlines() if line.startswith("WI ")]
    assert len(errs) == 8 and max(errs) < 1e-12, out
    rates = [float(v) for v in out.split("rates")[1].split()[:2]]
    assert rates[0] > 0 > rates[1], out  # MRST's flux is positive into the reservoir
    assert float(out.split("balance")[1].split()[0]) < 1e-8, out


# --------------------------------------------------------------------------- boundary exports
def test_boundary_selection_by_label_and_side():
    grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0])
    b = pebigrid.connections(grid).boundary
    sides = grid.info["num_side_segments"]
    assert b.vertical == "depth"
    assert np.array_equal(b.where("top"), np.flatnonzero(b.segment == sides))
    assert np.array_equal(b.where("bottom"), np.flatnonzero(b.segment == sides + 1))
    assert np.array_equal(b.where("sides"), np.flatnonzero(b.segment < sides))
    assert np.array_equal(b.where([0, "top"]),
                          np.flatnonzero((b.segment == 0) | (b.segment == sides)))
    assert b.where(None).size == 0 and b.where(True).size == b.faces.size
    mask = b.face_centers[:, 0] < np.median(b.face_centers[:, 0])
    assert np.array_equal(b.where(mask), np.flatnonzero(mask))
    with pytest.raises(OptionError, match="segment label 999"):
        b.where(999)
    with pytest.raises(OptionError, match="'left'"):
        b.where("left")
    with pytest.raises(OptionError, match="one value per boundary face"):
        b.where(mask[:-1])
    with pytest.raises(OptionError, match="needs a 3D grid"):
        pebigrid.connections(geothermal()).boundary.where("top")


def _tpfa_from_mesh(mesh, fixed, p_exact):
    """A two-point solve with the numbers of a TOUGH MESH as read back: T = A / (D1 + D2),
    the elements in ``fixed`` held at the exact pressure of their centres."""
    n = mesh["names"].size
    i, j = mesh["cells"].T
    t = mesh["areas"] / mesh["distances"].sum(axis=1)
    a = sp.csr_matrix((np.r_[t, t, -t, -t], (np.r_[i, j, i, j], np.r_[i, j, j, i])),
                      shape=(n, n)).tolil()
    rhs = np.zeros(n)
    dim = 2 if np.all(mesh["centers"][:, 2] == 0) else 3
    p_fix = p_exact(mesh["centers"][fixed, :dim])
    for k, p in zip(fixed, p_fix):
        a.rows[k], a.data[k] = [k], [1.0]
        rhs[k] = p
    return spla.spsolve(a.tocsc(), rhs)


@pytest.mark.parametrize("layered", [False, True])
def test_tough_boundary_elements_hold_a_linear_field(layered, tmp_path):
    """Boundary elements on every boundary face, read back by toughio and by us: a
    two-point solve on the file's own numbers, the boundary elements at a linear field,
    gives that field in every cell to the precision of 10-character fields."""
    import toughio

    from pebigrid.io.tough import read_tough_mesh, write_tough_mesh

    grid = fig112()
    if layered:
        grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0])
    path = tmp_path / "MESH"
    names = write_tough_mesh(grid, path, boundary=True, boundary_material="BOUND")
    b = pebigrid.connections(grid).boundary
    nc, nb = grid.num_cells, b.faces.size
    assert names.size == nc + nb and len(set(names.tolist())) == nc + nb
    back = toughio.read_input(str(path), file_format="tough")
    assert len(back["elements"]) == nc + nb
    assert len(back["connections"]) == int((grid.neighbors >= 0).all(axis=1).sum()) + nb
    last = back["elements"][str(names[-1])]
    assert last["material"] == "BOUND" and last["volume"] == 1e50
    mesh = read_tough_mesh(path)
    grad = np.array([1.0, 0.37, 0.23][:grid.dim])
    origin = grid.nodes.min(axis=0)

    def p_exact(x):
        return (x - origin) @ grad

    p = _tpfa_from_mesh(mesh, np.arange(nc, nc + nb), p_exact)
    exact = p_exact(grid.sites * ([1.0, 1.0, -1.0] if layered else 1.0))  # as written
    assert np.abs(p[:nc] - exact).max() / np.ptp(exact) < 1e-5
    if layered:  # z is depth, written as elevation; a top boundary element lies above
        assert np.allclose(mesh["centers"][:nc, 2], -grid.sites[:, 2], rtol=1e-6)
        top = nc + np.flatnonzero(np.isin(np.arange(nb), b.where("top")))
        conn_top = np.isin(mesh["cells"][:, 1], top)
        assert (mesh["gravity_cosines"][conn_top] < -0.9).all()


def test_tough_boundary_options_by_segment(tmp_path):
    from pebigrid.io.tough import read_tough_mesh, write_tough_mesh

    grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0])
    sides = grid.info["num_side_segments"]
    b = pebigrid.connections(grid).boundary
    names = write_tough_mesh(grid, tmp_path / "MESH", boundary=["top", "bottom"],
                             boundary_material={sides: "TOP", sides + 1: "BOT"},
                             boundary_volume=0.0)
    mesh = read_tough_mesh(tmp_path / "MESH")
    nb = b.where(["top", "bottom"]).size
    assert names.size == grid.num_cells + nb
    mats = mesh["materials"][grid.num_cells:]
    assert set(mats.tolist()) == {"TOP", "BOT"}
    assert (mesh["volumes"][grid.num_cells:] == 0).all()
    with pytest.raises(OptionError, match=r"no material for boundary segment\(s\)"):
        write_tough_mesh(grid, tmp_path / "M2", boundary=True,
                         boundary_material={sides: "TOP"})
    with pytest.raises(OptionError, match="boundary_volume"):
        write_tough_mesh(grid, tmp_path / "M2", boundary=True, boundary_volume=-1.0)


def test_tough_gener_of_the_geothermal_wells(tmp_path):
    """GENER records of the eight 1.6.6 wells on a layered grid, read back by toughio:
    the injectors' rates split by well index, the producers on deliverability with the
    Peaceman index as productivity index."""
    import toughio

    from pebigrid.io.tough import write_tough_gener, write_tough_mesh

    grid = pebigrid.make_layered_grid(geothermal(), [10.0, 5.0, 20.0])
    ws = pebigrid.well_completions(grid, permeability=1e-13)
    names = write_tough_mesh(grid, tmp_path / "MESH")
    rate = {w.name: 5.0 for w in ws[:4]}
    pressure = {w.name: 1.5e7 for w in ws[4:]}
    count = write_tough_gener(tmp_path / "GENER", ws, names, rate=rate, pressure=pressure,
                              enthalpy={w.name: 4e5 for w in ws[:4]})
    assert count == sum(w.cells.size for w in ws)
    gens = toughio.read_input(str(tmp_path / "GENER"), file_format="tough")["generators"]
    assert len(gens) == count and len({g["name"] for g in gens}) == count
    k = 0
    for w in ws:
        got = gens[k:k + w.cells.size]
        k += w.cells.size
        assert [g["label"] for g in got] == names[w.cells].tolist()
        gx = np.array([g["rates"] for g in got])
        if w.name in rate:
            assert {g["type"] for g in got} == {"MASS"}
            assert gx.sum() == pytest.approx(5.0, rel=1e-6)
            assert np.allclose(gx / gx.sum(), w.well_index / w.well_index.sum(), rtol=1e-6)
            assert {g["specific_enthalpy"] for g in got} == {4e5}
        else:
            assert {g["type"] for g in got} == {"DELV"}
            assert np.allclose(gx, w.well_index, rtol=1e-6)
    with pytest.raises(OptionError, match="exactly one of rate and pressure"):
        write_tough_gener(tmp_path / "G2", ws, names, rate=rate)
    with pytest.raises(OptionError, match="unknown well"):
        write_tough_gener(tmp_path / "G2", ws, names, rate=1.0, pressure={"nope": 1.0})


@pytest.mark.parametrize("layered", [False, True])
def test_pflotran_boundary_regions_give_an_exact_two_point_solve(layered, tmp_path):
    """The .uge and its boundary region (.ex), read back, with PFLOTRAN's distances
    (|point - centre| at a boundary face): a two-point solve with a linear field on the
    boundary points gives it in every cell to round-off; the well regions list the
    completed cells."""
    from pebigrid.io.pflotran import read_pflotran_region, read_pflotran_uge

    grid = fig112()
    if layered:
        grid = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0])
    path = tmp_path / "grid.uge"
    files = pebigrid.write_pflotran_uge(grid, path, boundaries={"all": True}, wells=True)
    ws = pebigrid.well_completions(grid)
    assert set(files) == {"all", *(w.name.replace(" ", "_") for w in ws)}
    for w in ws:
        back = read_pflotran_region(files[w.name.replace(" ", "_")])
        assert np.array_equal(back["cells"], w.cells)
    uge = read_pflotran_uge(path)
    ex = read_pflotran_region(files["all"])
    n = uge["centers"].shape[0]
    c = uge["centers"]
    i, j = uge["cells"].T
    # PFLOTRAN's interior distances: the two centres' projections on the face point
    t = uge["areas"] / np.linalg.norm(c[i] - c[j], axis=1)
    tb = ex["areas"] / np.linalg.norm(ex["points"] - c[ex["cells"]], axis=1)
    grad = np.array([1.0, 0.37, 0.23])
    origin = np.zeros(3)
    origin[:grid.dim] = grid.nodes.min(axis=0)

    def p_exact(x):
        return (x - origin) @ grad

    a = sp.csr_matrix((np.r_[t, t, -t, -t], (np.r_[i, j, i, j], np.r_[i, j, j, i])),
                      shape=(n, n)) + sp.diags(np.bincount(ex["cells"], tb, n))
    p = spla.spsolve(a.tocsc(), np.bincount(ex["cells"], tb * p_exact(ex["points"]), n))
    exact = p_exact(c)
    assert np.abs(p - exact).max() / np.ptp(exact) < 1e-9
    with pytest.raises(OptionError, match="needs a name"):
        pebigrid.write_pflotran_uge(grid, path, boundaries={" ": True})
    with pytest.raises(OptionError, match="segment label 999"):
        pebigrid.write_pflotran_uge(grid, path, boundaries={"x": 999})


# --------------------------------------------------------------------------- MODFLOW 6
def _mf6_solve(gwf, k):
    """Heads from the loaded DISU/DISV + GHB of a flopy model, with MODFLOW 6's own
    conductances (confined: vertical hwva k / (cl1 + cl2), horizontal hwva k t1 t2 /
    (t1 cl2 + t2 cl1)), k uniform; returns the heads by MODFLOW node number."""
    dis = gwf.disu
    iac = np.asarray(dis.iac.array)
    ja = np.asarray(dis.ja.array)
    ihc = np.asarray(dis.ihc.array)
    cl12, hwva = np.asarray(dis.cl12.array), np.asarray(dis.hwva.array)
    thick = np.asarray(dis.top.array) - np.asarray(dis.bot.array)
    n = thick.size
    ptr = np.r_[0, np.cumsum(iac)]
    rows = np.repeat(np.arange(n), iac)
    assert np.array_equal(ja[ptr[:-1]], np.arange(n))  # each row starts with the cell
    off = np.ones(ja.size, bool)
    off[ptr[:-1]] = False
    r, c = rows[off], ja[off]
    where = {(a, b): e for e, (a, b) in enumerate(zip(r.tolist(), c.tolist()))}
    back = np.array([where[(b, a)] for a, b in zip(r.tolist(), c.tolist())])
    cl1, cl2, hw = cl12[off], cl12[off][back], hwva[off]
    assert np.array_equal(hw, hw[back]) and np.array_equal(ihc[off], ihc[off][back])
    t1, t2 = thick[r], thick[c]
    cond = np.where(ihc[off] == 0, hw * k / (cl1 + cl2),
                    hw * k * t1 * t2 / (t1 * cl2 + t2 * cl1))
    a = sp.csr_matrix((cond, (r, c)), shape=(n, n))
    a = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
    ghb = gwf.get_package("ghb").stress_period_data.get_data(0)
    cells = np.array([cid[0] for cid in ghb["cellid"]], dtype=np.int64)
    a = a + sp.diags(np.bincount(cells, ghb["cond"], n))
    return spla.spsolve(a.tocsc(), np.bincount(cells, ghb["cond"] * ghb["bhead"], n))


@pytest.mark.parametrize("name", ["composite_3d", "eroded"])
def test_modflow_disu_is_exact_for_a_linear_head(name, tmp_path):
    """DISU of a 3D PEBI grid (a fault and a deviated well) and of an eroded layered
    grid (pinch-outs DISV cannot hold), loaded back by flopy: MODFLOW's conductances from
    the file's numbers and the GHB on every boundary face reproduce a linear head to
    round-off; the cell volumes sum to the grid's; WEL and HFB hold the wells and the
    fault faces."""
    flopy = pytest.importorskip("flopy")
    from pebigrid.io.modflow import write_modflow_disu

    if name == "composite_3d":
        grid = composite_3d()
        ws = pebigrid.well_completions(grid, radius=0.01)
    else:
        layered = pebigrid.make_layered_grid(geothermal(), [5.0, 12.0, 3.0, 6.0])
        comp = np.arange(geothermal().num_cells) % 3
        grid, _ = pebigrid.erode_layers(layered, comp, [0, 1, 2], [1, 0, 1])
        ws = pebigrid.well_completions(grid)
    grad = np.array([1.0, 0.37, 0.23])
    sign = -1.0 if grid.info.get("vertical") == "depth" else 1.0

    def head(x):
        return x @ (grad * [1.0, 1.0, sign])   # a linear field of the elevation

    write_modflow_disu(grid, tmp_path, name="m", k=3.0, ghb={"all": head}, wells=ws,
                       well_rates={ws[0].name: -7.5}, hfb=1e-4)
    gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path), verbosity_level=0).get_model()
    dis = gwf.disu
    vol = np.asarray(dis.area.array) * (np.asarray(dis.top.array) - np.asarray(dis.bot.array))
    assert vol.sum() == pytest.approx(grid.geometry.cell_volumes.sum(), rel=1e-12)
    h = _mf6_solve(gwf, 3.0)
    exact = head(grid.sites)
    assert np.abs(h - exact).max() / np.ptp(exact) < 1e-9
    wel = gwf.get_package("wel").stress_period_data.get_data(0)
    assert wel["q"].sum() == pytest.approx(-7.5, rel=1e-12)
    assert sorted(c[0] for c in wel["cellid"]) == sorted(ws[0].cells.tolist())
    nb = grid.neighbors
    fault = (grid.face_constraint >= 0) & (nb >= 0).all(axis=1) & \
        (np.abs(grid.geometry.face_normals[:, 2]) <= 0.5)
    hfb = gwf.get_package("hfb").stress_period_data.get_data(0)
    assert len(hfb) == int(fault.sum()) > 0


def test_modflow_disv_of_an_eroded_grid_from_the_cli(tmp_path):
    """`pebigrid build` of a layered case with erosion, to .disv: the removed cells are
    inactive (idomain 0) and the active ones are the other files' cells."""
    flopy = pytest.importorskip("flopy")
    from pebigrid.cli import main

    case = tmp_path / "case.toml"
    text = (ROOT / "examples" / "geothermal_1_6_6.toml").read_text()
    case.write_text(text + "\n[layers]\nthickness = [5.0, 12.0, 3.0]\n"
                    "erode_top = [0, 1, 1, 0, 2, 1]\n")
    (tmp_path / "ws").mkdir()
    assert main(["build", str(case), "-o", str(tmp_path / "ws" / "geo.disv"), "-q"]) == 0
    assert main(["build", str(case), "-o", str(tmp_path / "geo.npz"), "-q"]) == 0
    grid = pebigrid.read(tmp_path / "geo.npz")
    gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path / "ws"),
                                      verbosity_level=0).get_model()
    idomain = np.asarray(gwf.disv.idomain.array)
    assert int((idomain > 0).sum()) == grid.num_cells < idomain.size


def test_modflow_disv_boundary_and_wells_on_a_2d_grid(tmp_path):
    """A 2D grid under uniform layers: GHB on the west edge, CHD on the east, the grid's
    wells in WEL, its faults as HFB, in (layer, cell) ids flopy loads."""
    flopy = pytest.importorskip("flopy")
    grid = fig112()
    b2 = pebigrid.connections(grid).boundary
    west = int(b2.segment[np.argmin(b2.face_centers[:, 0])])
    east = int(b2.segment[np.argmax(b2.face_centers[:, 0])])
    pebigrid.write_modflow_disv(grid, tmp_path, name="m", top=0.0, botm=[-10.0, -30.0],
                                ghb={west: 100.0}, chd=[(east, 90.0)],
                                wells=[WELLS[1][0] * 1000.0 + [4.5e5, 6.2e6]],
                                well_rates=-50.0, hfb={0: 1e-3, 2: 0.0})
    gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path), verbosity_level=0).get_model()
    ghb = gwf.get_package("ghb").stress_period_data.get_data(0)
    chd = gwf.get_package("chd").stress_period_data.get_data(0)
    n_west = int((b2.segment == west).sum())
    assert len(ghb) == 2 * n_west and set(ghb["bhead"].tolist()) == {100.0}
    assert {c[0] for c in ghb["cellid"]} == {0, 1}
    # GHB conductance K A / d with A = length x layer thickness
    conds = np.sort(ghb["cond"])
    expect = np.sort(np.concatenate([b2.transmissibilities[b2.segment == west] * t
                                     for t in (10.0, 20.0)]))
    assert np.allclose(conds, expect, rtol=1e-12)
    assert len({tuple(c) for c in chd["cellid"]}) == len(chd)
    wel = gwf.get_package("wel").stress_period_data.get_data(0)
    assert wel["q"].sum() == pytest.approx(-50.0)
    hfb = gwf.get_package("hfb").stress_period_data.get_data(0)
    on = (grid.face_constraint >= 0) & (grid.neighbors >= 0).all(axis=1)
    assert len(hfb) == 2 * int((on & np.isin(grid.face_constraint, [0, 2])).sum())
    with pytest.raises(OptionError, match="uniform layers"):
        pebigrid.write_modflow_disv(grid, tmp_path / "x", top=np.zeros(grid.num_cells) +
                                    np.arange(grid.num_cells) * 1e-3, botm=-10.0,
                                    ghb={west: 1.0})
    with pytest.raises(OptionError, match="need wells"):
        pebigrid.write_modflow_disv(grid, tmp_path / "x", top=0.0, botm=-1.0,
                                    well_rates=1.0, chd={east: 1.0})


def test_modflow_disu_through_write(tmp_path):
    flopy = pytest.importorskip("flopy")
    from pebigrid.errors import ReadError

    grid = composite_3d()
    pebigrid.write(grid, tmp_path / "run" / "box.disu", k=2.0, chd={"top": 1.0})
    gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path / "run"),
                                      verbosity_level=0).get_model("box")
    assert gwf.disu.nodes.get_data() == grid.num_cells
    chd = gwf.get_package("chd").stress_period_data.get_data(0)
    top = pebigrid.connections(grid).boundary
    assert len(chd) == np.unique(top.cells[top.where("top")]).size
    with pytest.raises(ReadError, match="flopy"):
        pebigrid.read(tmp_path / "run" / "box.disu")
    with pytest.raises(InvalidGridError, match="3D grid"):
        pebigrid.write(fig112(), tmp_path / "run" / "flat.disu")


# --------------------------------------------------------------------------- worked example
MRST_SIM = """
load('geothermal_sim.mat');
G = computeGeometry(G);
rock = makeRock(G, rock.perm, 0.2);
for k = 1:numel(W)
  W(k).type = 'bhp';
  W(k).val = 1e5 + 1000 * 9.81 * W(k).dZ(1) + 5e5 * (2 * (k <= 4) - 1);
end
fluid = initSingleFluid('mu', 1e-3, 'rho', 1000);
state = incompTPFA(initResSol(G, 1e7), G, computeTrans(G, rock), fluid, 'wells', W, 'bc', bc);
qw = 0; for k = 1:numel(W), qw = qw + sum(state.wellSol(k).flux); end
N = G.faces.neighbors(bc.face, :); s = 1 - 2 * (N(:, 1) == 0);
qb = sum(s .* state.flux(bc.face));
printf('inj %.6e prod %.6e\\n', sum(state.wellSol(1).flux), sum(state.wellSol(5).flux));
printf('balance %.3e\\n', abs(qw - qb) / abs(sum(state.wellSol(5).flux)));
printf('nbc %d pmin %.6e pmax %.6e\\n', numel(bc.face), min(state.pressure), max(state.pressure));
"""


@functools.lru_cache(maxsize=None)
def _geothermal_example():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "geothermal_1_6_6", ROOT / "examples" / "geothermal_1_6_6.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, mod.build(cell_size=60.0)


@pytest.mark.slow
def test_worked_example_simulation_inputs(tmp_path):
    """examples/geothermal_1_6_6.py's simulation inputs (eight wells, hydrostatic sides),
    read back by each simulator's reader; and where Octave and MRST are here, MRST's
    incompTPFA runs on the .mat with its W and bc: injectors inject, producers produce and
    the wells balance the boundary inflow."""
    import flopy
    import toughio

    from pebigrid.io.pflotran import read_pflotran_region, read_pflotran_uge

    ex, model = _geothermal_example()
    files = ex.write_simulation_inputs(model, tmp_path)
    G = model["grid"]
    sides = pebigrid.connections(G, centers="centroids").boundary.where("sides")
    mesh = toughio.read_input(str(tmp_path / "MESH_bc"), file_format="tough")
    assert len(mesh["elements"]) == G.num_cells + sides.size
    gens = toughio.read_input(str(tmp_path / "GENER"), file_format="tough")["generators"]
    ws = pebigrid.well_completions(G, permeability=model["perm"] * ex.MILLIDARCY)
    assert len(ws) == 8 and len(gens) == sum(w.cells.size for w in ws)
    assert {g["type"] for g in gens} == {"MASS", "DELV"}
    assert read_pflotran_uge(tmp_path / "geothermal.uge")["centers"].shape[0] == G.num_cells
    assert read_pflotran_region(tmp_path / "geothermal_sides.ex")["cells"].size == sides.size
    gwf = flopy.mf6.MFSimulation.load(sim_ws=str(tmp_path / "modflow"),
                                      verbosity_level=0).get_model()
    assert int((np.asarray(gwf.disv.idomain.array) > 0).sum()) == G.num_cells
    assert len(gwf.get_package("ghb").stress_period_data.get_data(0)) == sides.size
    wel = gwf.get_package("wel").stress_period_data.get_data(0)
    assert wel["q"].sum() == pytest.approx(0.0, abs=1e-9)
    assert (tmp_path / "geothermal_wells.csv") in files
    if shutil.which("octave-cli") is None or not Path("/tmp/mrst-src/startup.m").exists():
        pytest.skip("GNU Octave with MRST (../shared/tools/mrst-octave.sh setup) not here")
    out = _octave(MRST_SIM, tmp_path)
    inj, prod = (float(v) for v in out.split("inj")[1].split()[:3:2])
    assert inj > 0 > prod, out
    assert float(out.split("balance")[1].split()[0]) < 1e-8, out
    assert int(out.split("nbc")[1].split()[0]) == sides.size, out


def test_case_file_writes_the_completion_table_and_writer_options(tmp_path):
    """A case with [output] wells = "wells.csv" and writer options for the .mat file:
    `pebigrid build` writes the completion table and MRST's W and bc."""
    from scipy.io import loadmat

    from pebigrid.cli import main

    case = tmp_path / "case.toml"
    text = (ROOT / "examples" / "geothermal_1_6_6.toml").read_text()
    import re

    text = re.sub(r"\[output\][^\[]*", "", text)   # the example's own outputs
    case.write_text(text + '\n[output]\nfile = "g.mat"\nwells = "wells.csv"\n'
                    'options = {wells = true, bc = {0 = 2e7, 50 = 1e7}}\n')
    assert main(["build", str(case), "-q"]) == 0
    rows = (tmp_path / "wells.csv").read_text().splitlines()
    grid = pebigrid.read(tmp_path / "g.mat")
    ws = pebigrid.well_completions(load_built(case))
    assert len(rows) == 1 + sum(w.cells.size for w in ws)
    m = loadmat(tmp_path / "g.mat")
    assert m["W"].size == len(ws) and m["bc"][0, 0]["face"].size > 0
    assert grid.num_cells == load_built(case).num_cells


def load_built(case):
    from pebigrid.cases.casefile import build_case, load_case

    return _quiet(build_case, load_case(case))


def test_modflow_maw_wells(tmp_path):
    """MAW multi-aquifer wells on DISU and DISV, loaded back by flopy: one well per
    completion table, a connection per completed cell with the conductance K x Peaceman
    index, a rate or a head per well."""
    flopy = pytest.importorskip("flopy")
    from pebigrid.io.modflow import write_modflow_disu

    grid = pebigrid.make_layered_grid(geothermal(), [10.0, 5.0, 20.0])
    ws = pebigrid.well_completions(grid, permeability=4.0)
    heads = {w.name: -990.0 for w in ws[4:]}
    rates = {w.name: 300.0 for w in ws[:4]}
    for kind in ("disu", "disv"):
        folder = tmp_path / kind
        if kind == "disu":
            write_modflow_disu(grid, folder, name="m", k=4.0, wells=True,
                               well_package="maw", well_rates=rates, well_heads=heads)
        else:
            pebigrid.write_modflow_disv(grid, folder, name="m", k=4.0, wells=True,
                                        well_package="maw", well_rates=rates,
                                        well_heads=heads)
        gwf = flopy.mf6.MFSimulation.load(sim_ws=str(folder), verbosity_level=0).get_model()
        maw = gwf.get_package("maw")
        pk = maw.packagedata.get_data()
        conn = maw.connectiondata.get_data()
        period = maw.perioddata.get_data(0)
        assert len(pk) == len(ws)
        assert {c.upper() for c in pk["condeqn"].tolist()} == {"SPECIFIED"}
        assert len(conn) == sum(w.cells.size for w in ws)
        wi = np.concatenate([w.well_index for w in ws])
        np.testing.assert_allclose(conn["hk_skin"], wi, rtol=1e-12)
        settings = sorted(str(v).upper() for v in period[period.dtype.names[1]].tolist())
        assert settings == ["RATE"] * 4 + ["WELL_HEAD"] * 4
    with pytest.raises(OptionError, match="exactly one of a rate"):
        write_modflow_disu(grid, tmp_path / "x", wells=True, well_package="maw",
                           well_rates=rates)
    with pytest.raises(OptionError, match="well_package"):
        write_modflow_disu(grid, tmp_path / "x", wells=True, well_package="mnw",
                           well_rates=1.0)
