"""meshio export (VTU, XDMF time series) and pyvista off-screen rendering."""

import meshio
import numpy as np
import pytest

import fem

LAW = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1 / 3)


@pytest.fixture(scope="module", params=[1, 2, 3])
def state(request):
    dim = request.param
    col = fem.Column(height=10.0, law=LAW, density=2000.0, dim=dim, elements=8, surcharge=1e4, lateral_elements=2)
    return fem.geostatic(col)


def test_vtu_round_trip_keeps_fields(state, tmp_path):
    md = fem.modes(state, k=2)
    path = fem.export_vtu(state, tmp_path / "column.vtu", mode_shapes=md.shapes)
    m = meshio.read(path)
    ref = fem.column_mesh(state, mode_shapes=md.shapes)
    assert set(fem.CELL_FIELDS) <= set(m.cell_data) and "mode_2" in m.point_data
    assert np.allclose(m.cell_data["shear_speed"][0], ref.cell_data["shear_speed"][0], rtol=1e-12)
    assert np.allclose(m.point_data["displacement"], ref.point_data["displacement"], rtol=1e-12)


def test_xdmf_time_series_round_trip(state, tmp_path):
    w = fem.propagate(state, fem.Ricker(frequency=40.0), [5.0], duration=0.05, snapshot_every=20)
    path = fem.export_xdmf(state, w.snapshot_times, w.snapshots, tmp_path / "waves.xdmf")
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        reader.read_points_cells()
        t, point_data, _ = reader.read_data(reader.num_steps - 1)
        assert reader.num_steps == len(w.snapshot_times)
    assert np.isclose(t, w.snapshot_times[-1]) and (tmp_path / "waves.h5").exists()
    assert np.allclose(point_data["displacement"], fem.column_mesh(state, w.snapshots[-1]).point_data["displacement"])


def test_render_field_and_mode_shape_to_png(state, tmp_path):
    ok, reason = fem.renderer_available()
    if not ok:
        pytest.skip(reason)
    md = fem.modes(state, k=1)
    a = fem.render_png(state, tmp_path / "vs.png", field="shear_speed")
    b = fem.render_png(state, tmp_path / "mode1.png", field="shear", mode_shape=md.shapes[0])
    for p in (a, b):
        assert p.exists() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_rejects_unknown_field(state, tmp_path):
    with pytest.raises(ValueError, match="field"):
        fem.render_png(state, tmp_path / "x.png", field="temperature")


def test_quadratic_elements_export_vertex_values(tmp_path):
    col = fem.Column(height=10.0, law=LAW, density=2000.0, dim=2, elements=4, order=2, surcharge=1e4, lateral_elements=1)
    s = fem.geostatic(col)
    m = meshio.read(fem.export_vtu(s, tmp_path / "q2.vtu"))
    disc = col.discretization
    top = np.isclose(m.points[:, 1], 10.0)
    uy_top = s.displacement[disc.basis.nodal_dofs[1]][top]
    assert m.cells[0].type == "quad" and np.allclose(m.point_data["displacement"][top, 1], uy_top)
