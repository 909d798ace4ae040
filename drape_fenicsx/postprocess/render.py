"""Figures of the formed plies (pyvista off-screen, matplotlib): one renderer for every picture.

* ``render_plies``: one field, one panel per ply (plies drawn over each other would
  z-fight), the same camera and colour range in every panel, the colour bar in its own
  column beside the parts;
* ``render_formed_3d``: the formed stack with the tools at their final position (tool
  surfaces are the zero level set of their signed distance, sampled around the blank);
* ``plot_outlines``: plan view of the initial and formed outline of every ply (draw-in);
  with several runs it overlays them (``drape compare``).

Colour ranges: ``colour_range`` takes the finite min / max over every ply and widens a
range that is (nearly) constant to +-5 % around the value, so a uniform field shows as one
mid-range colour with readable tick labels, not as the first colour of the map.

VTK's warnings (not its errors) are silenced: without an X display VTK first tries X and
prints a "bad X server connection" warning before it falls back to EGL / OSMesa.
"""

from __future__ import annotations

import os

import numpy as np

PANEL_PX = (640, 560)  # one ply panel (width, height)
BAR_PX = 230  # the colour-bar column


def quiet_vtk():
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    from vtkmodules.vtkCommonCore import vtkLogger

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)


def colour_range(arrays, symmetric: bool = False) -> tuple[float, float]:
    """(lo, hi) over the finite values of all arrays; constant ranges widened (module docstring)."""
    vals = [np.asarray(a, float).ravel() for a in arrays]
    vals = np.concatenate([v[np.isfinite(v)] for v in vals]) if vals else np.zeros(0)
    if vals.size == 0:
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    if symmetric:
        m = max(abs(lo), abs(hi))
        lo, hi = -m, m
    if hi - lo <= 1e-9 * max(1.0, abs(hi), abs(lo)):
        pad = 0.05 * abs(hi) if hi != 0.0 else 1e-3
        lo, hi = lo - pad, hi + pad
    return lo, hi


def _camera(plotter, view: str):
    if view == "top":
        plotter.view_xy()
    else:
        plotter.view_isometric()
        plotter.camera.elevation = 20
    plotter.reset_camera()
    plotter.camera.zoom(1.02)


def render_plies(path, plies, scalar: str, label: str, *, clim=None, cmap="viridis", title: str = "",
                 annotations: dict | None = None, n_colors: int | None = None, view: str = "iso",
                 point_data: bool = False):
    """One panel per ply coloured by ``scalar`` (cell data, or point data), colour bar beside them.

    plies: ``gather.PlyMesh`` list (rank 0). annotations: {value: text} for a categorical field.
    """
    quiet_vtk()
    import pyvista as pv

    n = len(plies)
    plotter = pv.Plotter(off_screen=True, shape=(1, n + 1), col_weights=[1.0] * n + [BAR_PX / PANEL_PX[0]],
                         window_size=(PANEL_PX[0] * n + BAR_PX, PANEL_PX[1]), border=False)
    if clim is None:
        data = [(p.point_data if point_data else p.cell_data)[scalar] for p in plies]
        clim = colour_range(data)
    kw = {"n_colors": n_colors} if n_colors else {}
    actor = None
    for j, ply in enumerate(plies):
        plotter.subplot(0, j)
        poly = ply.polydata()
        actor = plotter.add_mesh(poly, scalars=scalar, preference="point" if point_data else "cell", cmap=cmap,
                                 clim=clim, show_scalar_bar=False, annotations=annotations, **kw)
        plotter.add_text(ply.name, position="upper_left", font_size=13)
        _camera(plotter, view)
    if title:
        plotter.subplot(0, 0)
        plotter.add_text(title, position="lower_left", font_size=10)
    plotter.subplot(0, n)
    # annotations are written left of the bar: move it right to leave them room
    plotter.add_scalar_bar(title=_bar_title(label), mapper=actor.mapper, vertical=True,
                           position_x=0.7 if annotations else 0.3, position_y=0.1, width=0.25, height=0.68,
                           title_font_size=18, label_font_size=16, n_labels=0 if annotations else 5, fmt="%.3g")
    if n > 1:
        plotter.link_views(list(range(n)))
    plotter.screenshot(str(path))
    plotter.close()
    return path


def tool_surfaces(model, bounds, spacing_mm: float | None = None):
    """Surfaces of the model's tools at their current travel, clipped to ``bounds``
    (xmin, xmax, ymin, ymax, zmin, zmax): [(name, pyvista PolyData)]."""
    quiet_vtk()
    import pyvista as pv

    b = np.asarray(bounds, float)
    ext = b[1::2] - b[0::2]
    h = spacing_mm or max(ext.max() / 160.0, 0.5)
    dims = np.maximum((ext / h).astype(int) + 1, 2)
    grid = pv.ImageData(dimensions=dims, spacing=tuple(ext / (dims - 1)), origin=tuple(b[0::2]))
    out = []
    for tt in model.tool_terms:
        shape = tt.tool.shape
        if not hasattr(shape, "sdf_numpy"):
            continue
        x = grid.points - float(tt.s.value) * np.asarray(tt.tool.direction, float)
        try:
            grid.point_data["sdf"] = np.asarray(shape.sdf_numpy(x), float)
        except (NotImplementedError, AttributeError, TypeError):
            continue  # a shape without a numpy evaluation (drawn by no one)
        surf = grid.contour([0.0], scalars="sdf")
        if surf.n_points:
            out.append((tt.tool.name, surf))
    return out


def render_formed_3d(path, model, stack, scalar: str = "shear_angle_deg", label: str = "shear angle [deg]",
                     clim=None, cmap="coolwarm", title: str = "", tools=None):
    """The formed stack (top ply coloured by ``scalar``, the others grey) in the tools, cut open.

    The tools (``tools``: output of ``tool_surfaces``) are drawn translucent and only behind
    the plane y = centre of the part, so the part is seen inside them from the front;
    ``stack`` is the gathered stack (rank 0).
    """
    quiet_vtk()
    import pyvista as pv

    plies = stack.plies()
    plotter = pv.Plotter(off_screen=True, window_size=(1400, 900))
    top = plies[-1]
    poly = top.polydata()
    clim = clim or colour_range([poly.cell_data[scalar]], symmetric=True)
    plotter.add_mesh(poly, scalars=scalar, cmap=cmap, clim=clim,
                     scalar_bar_args={"title": _bar_title(label), "vertical": True, "position_x": 0.88,
                                      "position_y": 0.2, "width": 0.05, "height": 0.6, "fmt": "%.3g",
                                      "title_font_size": 16, "label_font_size": 14})
    for ply in plies[:-1]:
        plotter.add_mesh(ply.polydata(), color="#bbbbbb")
    colours = ["#6f6f6f", "#c49c6b", "#6b8fc4", "#8fc46b"]
    yc = 0.5 * (stack.points[:, 1].min() + stack.points[:, 1].max())
    legend = []
    for i, (name, surf) in enumerate(tools or []):
        half = surf.clip(normal=(0.0, -1.0, 0.0), origin=(0.0, yc, 0.0))  # keep the far half (y > yc)
        if half.n_points:
            c = colours[i % len(colours)]
            plotter.add_mesh(half, color=c, opacity=0.35, smooth_shading=True)
            legend.append([name, c])
    if legend:
        plotter.add_legend(legend, bcolor="white", face="rectangle", loc="lower left", size=(0.1, 0.03 * len(legend)))
    plotter.add_text(title or "formed part in the tools (tools cut open)", position="upper_left", font_size=11)
    plotter.view_xz()  # from -y: the cut face of the tools towards the camera
    plotter.camera.elevation = 38
    plotter.camera.azimuth = -20
    plotter.reset_camera()
    plotter.camera.zoom(1.25)
    plotter.screenshot(str(path))
    plotter.close()
    return path


def _bar_title(label: str) -> str:
    """'shear angle [deg]' -> two lines, so a title fits over a narrow colour bar."""
    name, _, unit = label.rpartition(" [")
    return f"{name}\n[{unit}" if name else label


def plot_outlines(path, runs, title: str = "draw-in: outline in plan view"):
    """Plan view of the outlines, one panel per ply. runs: [(label, [PlyMesh...])]; the
    reference outline of the first run is drawn dashed, each run's formed outline solid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [p.name for p in runs[0][1]]
    n = len(names)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), dpi=110, squeeze=False)
    for k, name in enumerate(names):
        ax = axes[k // cols][k % cols]
        for r, (lab, plies) in enumerate(runs):
            ply = next((p for p in plies if p.name == name), None)
            if ply is None:
                continue
            for i, loop in enumerate(ply.boundary_loops()):
                if r == 0:
                    ax.plot(*ply.reference[loop, :2].T, "k--", lw=0.8, label="initial" if i == 0 else None)
                ax.plot(*ply.points[loop, :2].T, color=f"C{r}", lw=1.4, label=f"formed: {lab}" if i == 0 else None)
        ax.set_title(name, fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="center")  # the middle of an outline is empty
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.96))
    fig.savefig(path)
    plt.close(fig)
    return path
