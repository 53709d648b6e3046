"""Export (meshio: VTU, XDMF time series) and off-screen rendering (pyvista: PNG) of column fields.

Every function takes an explicit output path; nothing here chooses where files go. Point coordinates are
written in 3D with the vertical axis y for 1D and 2D columns (the 1D column stands on the y axis) and z
for 3D columns. Point data: ``displacement`` (3-vector) [m]; cell data (element averages over the
quadrature points): ``mean_stress``, ``vertical_stress``, ``horizontal_stress``, ``pore_pressure`` [Pa],
``bulk``, ``shear``, ``bulk_dynamic`` [Pa], ``shear_speed``, ``p_speed`` [m/s].
"""

from __future__ import annotations

import contextlib
import functools
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
from skfem.io.meshio import to_meshio

from fem.geostatic import GeostaticResult

__all__ = ["column_mesh", "export_vtu", "export_xdmf", "render_png", "renderer_available", "CELL_FIELDS"]

CELL_FIELDS = ("mean_stress", "vertical_stress", "horizontal_stress", "pore_pressure", "bulk", "shear",
               "bulk_dynamic", "shear_speed", "p_speed")


def _points_and_cells(s: GeostaticResult):
    disc = s.column.discretization
    mesh = disc.mesh
    mio = to_meshio(mesh, encode_cell_data=False)
    pts = np.zeros((mesh.p.shape[1], 3))
    if s.column.dim == 1:
        pts[:, 1] = mesh.p[0]
    else:
        pts[:, : s.column.dim] = mesh.p.T
    return pts, mio.cells


def _vector_at_vertices(s: GeostaticResult, u: np.ndarray) -> np.ndarray:
    disc = s.column.discretization
    nd = disc.basis.nodal_dofs            # (ncomp, n_vertices)
    out = np.zeros((nd.shape[1], 3))
    for c in range(disc.ncomp):
        out[:, c] = u[nd[c]]
    return out


def _cell_fields(s: GeostaticResult) -> dict:
    f = s.fields
    vc = s.column.vertical_component
    w = f.weights
    rho = f.density
    values = {
        "mean_stress": f.mean_stress, "vertical_stress": -f.stress[vc, vc], "horizontal_stress": -f.stress[0, 0],
        "pore_pressure": f.pore_pressure, "bulk": f.bulk, "shear": f.shear, "bulk_dynamic": f.bulk_dynamic,
        "shear_speed": np.sqrt(f.shear / rho), "p_speed": np.sqrt((f.bulk_dynamic + 4.0 * f.shear / 3.0) / rho),
    }
    return {k: [np.sum(v * w, axis=1) / np.sum(w, axis=1)] for k, v in values.items()}


def column_mesh(s: GeostaticResult, displacement: np.ndarray | None = None, mode_shapes=None) -> meshio.Mesh:
    """The column as a :class:`meshio.Mesh` with its geostatic fields (and optional mode shapes)."""
    pts, cells = _points_and_cells(s)
    point_data = {"displacement": _vector_at_vertices(s, s.displacement if displacement is None else displacement)}
    if mode_shapes is not None:
        for i, x in enumerate(np.atleast_2d(mode_shapes)):
            point_data[f"mode_{i + 1}"] = _vector_at_vertices(s, x)
    return meshio.Mesh(pts, cells, point_data=point_data, cell_data=_cell_fields(s))


def export_vtu(s: GeostaticResult, path, mode_shapes=None) -> Path:
    """Write the geostatic fields (and optional mode shapes, (k, N) array) to a VTU file at ``path``."""
    path = Path(path)
    meshio.write(path, column_mesh(s, mode_shapes=mode_shapes), file_format="vtu")
    return path


def export_xdmf(s: GeostaticResult, times, displacements, path) -> Path:
    """Write a displacement time series (e.g. ``WaveResult.snapshot_times``, ``.snapshots``) to XDMF + HDF5.

    Parameters
    ----------
    s : GeostaticResult
    times : array_like (n,)  [s]
    displacements : array_like (n, N)  full dof vectors [m]
    path : str or Path  the ``.xdmf`` file (its ``.h5`` companion is written next to it)
    """
    path = Path(path)
    pts, cells = _points_and_cells(s)
    cell_data = _cell_fields(s)
    # meshio 5.3 writes the .h5 companion into the working directory: write from the target's folder
    path = path.resolve()
    with contextlib.chdir(path.parent), meshio.xdmf.TimeSeriesWriter(path) as writer:
        writer.write_points_cells(pts, cells)
        for t, u in zip(np.asarray(times, dtype=float), np.atleast_2d(displacements)):
            writer.write_data(float(t), point_data={"displacement": _vector_at_vertices(s, u)},
                              cell_data=cell_data)
    return path


_RENDER_PROBE = """
import pyvista as pv
pv.OFF_SCREEN = True
p = pv.Plotter(off_screen=True, window_size=(32, 32))
p.add_mesh(pv.Sphere())
p.screenshot(return_img=True)
p.close()
"""


@functools.lru_cache(maxsize=1)
def renderer_available() -> tuple[bool, str]:
    """Whether pyvista can render off screen here: (ok, reason if not).

    The probe runs in a child process, because VTK can abort the whole interpreter (not raise) when no
    OpenGL context can be created.
    """
    try:
        done = subprocess.run([sys.executable, "-c", _RENDER_PROBE], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"off-screen render probe failed to run: {exc}"
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no message"]
        return False, f"pyvista/VTK cannot render off screen (probe exit code {done.returncode}): {tail[0]}"
    return True, ""


def render_png(s: GeostaticResult, path, field: str = "shear_speed", mode_shape=None, scale: float | None = None,
               window_size=(600, 900)) -> Path:
    """Render a cell field of the column (optionally warped by a mode shape) to a PNG file at ``path``.

    Parameters
    ----------
    s : GeostaticResult
    path : str or Path
    field : str
        One of ``CELL_FIELDS``.
    mode_shape : ndarray (N,) or None
        Full dof vector to warp the mesh by (e.g. ``ModesResult.shapes[i]``).
    scale : float or None
        Warp factor [-]; default makes the largest displacement 10 % of the height.
    window_size : tuple of int
        Image size in pixels.
    """
    if field not in CELL_FIELDS:
        raise ValueError(f"field = {field!r} is outside the allowed set {CELL_FIELDS}")
    import pyvista as pv

    pv.OFF_SCREEN = True
    path = Path(path)
    mesh = column_mesh(s, displacement=mode_shape)
    grid = pv.from_meshio(mesh)
    if mode_shape is not None:
        d = grid.point_data["displacement"]
        amp = float(np.max(np.abs(d))) or 1.0
        factor = 0.1 * s.column.height / amp if scale is None else scale
        grid = grid.warp_by_vector("displacement", factor=factor)
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    kwargs = {"line_width": 10, "render_lines_as_tubes": True} if s.column.dim == 1 else {"show_edges": False}
    bar = {"vertical": True, "position_x": 0.82, "position_y": 0.1, "height": 0.8, "width": 0.06,
           "title": f"{field} [{'m/s' if field.endswith('speed') else 'Pa'}]", "fmt": "%.3g"}
    plotter.add_mesh(grid, scalars=field, preference="cell", scalar_bar_args=bar, **kwargs)
    if s.column.dim < 3:
        plotter.view_xy()
        plotter.camera.tight(padding=0.1)
        plotter.camera.zoom(0.75)                  # leave room for the colour bar on the right
    else:
        plotter.view_isometric()
    plotter.screenshot(str(path))
    plotter.close()
    return path
