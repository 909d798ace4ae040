"""One-page forming report: summary table, figures of every ply, the formed part with its tools.

``write_report(model, directory, history=...)`` (collective; files written by rank 0):

  report.md / report.html   the page (Markdown, and HTML rendered from it by ``page``)
  report_summary.json       the table as numbers, with the options used
  force_stroke.png          every ``*_force_N`` column of the history against ``stroke_mm``
  formed_3d.png             the formed stack with the tools at their final position
  shear_angle.png           shear angle (deg), one panel per ply, one colour range
  transverse_strain.png     transverse strain of the family with the larger |E_t| (signed)
  transverse_flags.png      +1 gap (E_t > 25 %), -1 compression (E_t < -10 %), 0 sound
  thickness.png             thickness estimate (mm)
  slip.png                  accumulated inter-ply slip (mm) of every ply that lies on another
  draw_in.png               plan view of the initial and formed outline of every ply

Summary figures per ply (``ply_summary``): max / area-weighted mean |shear| (deg), gap and
compression area (% of the deformed ply area, either fibre family flagged), zeta (1/mm,
``evaluate_wrinkling``), max / mean draw-in (mm, ``measure_draw_in``), max accumulated / net inter-ply slip
(mm; "-" for the bottom ply, which lies on no other ply), thickness range (mm) and max Vf.

History rows are those of ``Simulation.history`` (dicts with ``stroke_mm`` and
``<tool>_force_N``) or a path to a ``history.csv``. Figures: ``render`` (pyvista
off-screen, matplotlib) from the one gathered mesh of ``gather``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from drape_fenicsx import jsonio
from drape_fenicsx.postprocess.draw_in import measure_draw_in
from drape_fenicsx.postprocess.fields import VF_MAX, cell_state, layer_statistics
from drape_fenicsx.postprocess.layers import layers_of
from drape_fenicsx.postprocess.page import md_table, write_page
from drape_fenicsx.postprocess.render import (colour_range, plot_outlines, render_formed_3d, render_plies,
                                              tool_surfaces)
from drape_fenicsx.postprocess.series import close_ply_fields, write_ply_fields  # noqa: F401  (re-export)
from drape_fenicsx.postprocess.vtu import gather_formed
from drape_fenicsx.postprocess.wrinkling import evaluate_wrinkling

# (key in the summary rows, quantity, unit, format): the report's table, one column per ply
TABLE_ROWS = [
    ("shear_max_deg", "max shear angle", "deg", "{:.2f}"),
    ("shear_mean_deg", "mean shear angle (area-weighted)", "deg", "{:.2f}"),
    ("gap_area_percent", "gap area", "%", "{:.2f}"),
    ("compression_area_percent", "compression area", "%", "{:.2f}"),
    ("zeta_per_mm", "wrinkling parameter zeta", "1/mm", "{:.3g}"),
    ("draw_in_max_mm", "max draw-in", "mm", "{:.2f}"),
    ("draw_in_mean_mm", "mean draw-in", "mm", "{:.2f}"),
    ("slip_accumulated_max_mm", "max inter-ply slip, accumulated", "mm", "{:.3f}"),
    ("slip_net_max_mm", "max inter-ply slip, net", "mm", "{:.3f}"),
    ("thickness_min_mm", "min thickness", "mm", "{:.3f}"),
    ("thickness_max_mm", "max thickness", "mm", "{:.3f}"),
    ("vf_max", "max fibre volume fraction", "-", "{:.3f}"),
    ("area_mm2", "formed area", "mm^2", "{:.5g}"),
]
# ============================================================================ numbers
def ply_summary(model, *, gap_threshold: float = 0.25, compression_threshold: float = -0.10, vf0: float = 0.6,
                vf_max: float = VF_MAX, law: str = "compaction", wrinkling_options=None,
                corner_angle_deg: float = 20.0) -> list[dict]:
    """The summary figures of every ply (collective; same list on every rank)."""
    state = cell_state(model)
    rows = layer_statistics(model, gap_threshold=gap_threshold, compression_threshold=compression_threshold,
                            vf0=vf0, vf_max=vf_max, law=law, state=state)
    zeta = evaluate_wrinkling(model, **(wrinkling_options or {})).zeta
    di, _ = measure_draw_in(model, corner_angle_deg)
    for row, z, d in zip(rows, zeta, di):
        row["zeta_per_mm"] = float(z)
        row["draw_in_max_mm"] = d.max_mm
        row["draw_in_mean_mm"] = d.mean_mm
        row["draw_in_min_mm"] = d.min_mm
        row["draw_in_edges"] = d.as_dict()["edges"]
        row["thickness_range_mm"] = f"{row['thickness_min_mm']:.3f} - {row['thickness_max_mm']:.3f}"
    return rows


def _fmt(value, spec):
    if value is None:
        return "-"
    try:
        return spec.format(value)
    except (ValueError, TypeError):
        return str(value)


# ============================================================================ pictures
def _governing_strain(ply, two_families: bool) -> np.ndarray:
    """E_t of the family with the larger |E_t| (UD: the fibre's transverse strain only)."""
    e1, e2 = ply.cell_data["transverse_strain1"], ply.cell_data["transverse_strain2"]
    return np.where((np.abs(e1) >= np.abs(e2)) | (not two_families), e1, e2)


def render_figures(model, directory, stack, *, gap_threshold: float = 0.25, compression_threshold: float = -0.10,
                   law: str = "compaction", title: str = "") -> dict:
    """The report's figures of a gathered stack (``vtu.gather_formed``, rank 0 only): {kind: file name}."""
    lv = layers_of(model)
    directory = Path(directory)
    plies = stack.plies()
    for ply, fam in zip(plies, lv.families):
        ply.cell_data["governing_transverse_strain"] = _governing_strain(ply, fam == 2)
    head = f"{title}: " if title else ""
    files = {"formed_3d": "formed_3d.png", "shear": "shear_angle.png", "transverse": "transverse_strain.png",
             "flags": "transverse_flags.png", "thickness": "thickness.png", "draw_in": "draw_in.png"}
    b = np.array([stack.points.min(0), stack.points.max(0)])
    pad = np.array([0.08, 0.08, 0.0]) * (b[1] - b[0]) + np.array([5.0, 5.0, 8.0])
    bounds = np.column_stack([b[0] - pad, b[1] + pad]).ravel()
    shear_lim = colour_range([p.cell_data["shear_angle_deg"] for p in plies], symmetric=True)
    render_formed_3d(directory / files["formed_3d"], model, stack, clim=shear_lim,
                     tools=tool_surfaces(model, bounds), title=f"{head}formed part and tools")
    render_plies(directory / files["shear"], plies, "shear_angle_deg", "shear angle [deg]", clim=shear_lim,
                 cmap="coolwarm", title=f"{head}shear angle")
    m = max(colour_range([p.cell_data["governing_transverse_strain"] for p in plies], symmetric=True)[1],
            1.2 * gap_threshold)
    render_plies(directory / files["transverse"], plies, "governing_transverse_strain", "transverse GL strain [-]",
                 clim=(-m, m), cmap="coolwarm", title=f"{head}transverse strain (family with the larger |E_t|)")
    render_plies(directory / files["flags"], plies, "transverse_flag", "flag", clim=(-1.5, 1.5),
                 cmap=["#3b4cc0", "#dddddd", "#b40426"], n_colors=3,
                 annotations={-1.0: f"compr. <{compression_threshold:g}", 0.0: "sound", 1.0: f"gap >{gap_threshold:g}"},
                 title=f"{head}gap / compression flags")
    render_plies(directory / files["thickness"], plies, "thickness_mm", "thickness [mm]", cmap="viridis",
                 title=f"{head}thickness ({law} law)")
    if len(plies) > 1:
        files["slip"] = "slip.png"
        render_plies(directory / files["slip"], plies[1:], "slip_accumulated_mm", "accumulated slip [mm]",
                     cmap="viridis", point_data=True, title=f"{head}inter-ply slip on the ply below")
    plot_outlines(directory / files["draw_in"], [("this run", plies)], title=f"{head}draw-in: outlines in plan view")
    return files


def _history_rows(history) -> list[dict]:
    if history is None:
        return []
    if isinstance(history, (str, Path)):
        with open(history, newline="") as fh:
            return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(fh)]
    return [dict(r) for r in history]


def plot_force_stroke(history, path, stroke_key: str = "stroke_mm", force_keys=None, title: str = "",
                      force_limit_N: float | None = None) -> Path | None:
    """Tool forces (N) against the stroke (mm) from the history rows (matplotlib, rank-local);
    ``force_limit_N``: the press's stroke force limit, drawn as a dashed line."""
    rows = _history_rows(history)
    if not rows or stroke_key not in rows[0]:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = force_keys or [k for k in rows[0] if k.endswith("_force_N") and k != "damping_force_N"]
    s = np.array([float(r[stroke_key]) for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for k in keys:
        ax.plot(s, [float(r.get(k, np.nan)) for r in rows], marker=".", label=k.replace("_force_N", ""))
    if force_limit_N is not None:
        ax.axhline(force_limit_N, color="k", ls="--", lw=1.0, label=f"stroke force limit {force_limit_N:.4g} N")
    ax.set_xlabel("stroke [mm]")
    ax.set_ylabel("force [N]")
    ax.grid(True, alpha=0.3)
    if keys:
        ax.legend()
    ax.set_title(f"{title}: tool force vs stroke" if title else "tool force vs stroke")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


# ============================================================================ page
def summary_table(rows) -> str:
    """The summary figures as a Markdown table: one row per quantity, one column per ply."""
    body = [[q, u] + [_fmt(r.get(k), f) for r in rows] for k, q, u, f in TABLE_ROWS]
    return md_table(["quantity", "unit"] + [r["ply"] for r in rows], body)


def draw_in_table(rows) -> str:
    """Draw-in per outline edge of every ply (edges split at the outline's corners)."""
    body = []
    for r in rows:
        for e in r.get("draw_in_edges", []):
            (x0, y0), (x1, y1) = e["start_mm"], e["end_mm"]
            body.append([r["ply"], e["edge"], f"({x0:.0f}, {y0:.0f}) - ({x1:.0f}, {y1:.0f})",
                         _fmt(e["max_mm"], "{:.2f}"), _fmt(e["mean_mm"], "{:.2f}")])
    return md_table(["ply", "edge", "from - to (reference, mm)", "max [mm]", "mean [mm]"], body)


DEFINITIONS = [
    "**shear angle**: the change of the angle between the two fibre families (deg), positive when they close up;",
    "**transverse strain**: Green-Lagrange strain perpendicular to a fibre family; above the gap threshold "
    "tows open up (gaps), below the compression threshold they are compressed (wrinkling of tows);",
    "**thickness, fibre volume fraction**: from the area change J with the fibre volume conserved, "
    "Vf t J = Vf0 t0 (law 'compaction': the ply keeps its thickness until the packing limit Vf_max, "
    "then thickens; 'volume': t = t0 / J);",
    "**zeta**: wrinkling parameter, the area-weighted mean of |K_ply - K_tool| over the elements with the "
    "modified mean curvature K = (|k1| + |k2|) / 2 (after Haanappel and after Dong and Wang);",
    "**draw-in**: in plan view, how far an outline node now lies inside the initial outline of its ply (mm; "
    "negative where the ply spread outwards);",
    "**inter-ply slip**: sliding of a ply over the ply below it. Accumulated: the path length of the sliding "
    "of the two faces in contact over the stroke; net: the distance on the lower ply between the point now "
    "under a node and the point under it at the start (mm).",
]


def write_report(model, directory, history=None, *, title: str = "drape_fenicsx forming report",
                 gap_threshold: float = 0.25, compression_threshold: float = -0.10, vf0: float = 0.6,
                 vf_max: float = VF_MAX, law: str = "compaction", wrinkling_options=None,
                 corner_angle_deg: float = 20.0, pngs: bool = True, rows: list[dict] | None = None,
                 trust: list[str] | None = None, force_limit_N: float | None = None) -> dict:
    """Write the one-page report (module docstring); returns the file paths (every rank).

    ``rows``: the ``ply_summary`` of the model with these options, if the caller has it already;
    ``trust``: lines of the run's trust checks (solver statistics, energy ratios, equilibrium);
    ``force_limit_N``: the stroke force limit of the press, if the case has one.
    """
    directory = Path(directory)
    lv = layers_of(model)
    from drape_fenicsx.faults import on_rank0

    on_rank0(lv.comm, directory.mkdir, parents=True, exist_ok=True)
    opts = dict(gap_threshold=gap_threshold, compression_threshold=compression_threshold, vf0=vf0,
                vf_max=vf_max, law=law)
    if rows is None:
        rows = ply_summary(model, wrinkling_options=wrinkling_options, corner_angle_deg=corner_angle_deg, **opts)
    stack = gather_formed(model, field_options=opts, wrinkling_options=wrinkling_options,
                          corner_angle_deg=corner_angle_deg) if pngs else None
    paths = {"json": directory / "report_summary.json"}
    hist = _history_rows(history)

    def write():
        figures = render_figures(model, directory, stack, gap_threshold=gap_threshold,
                                 compression_threshold=compression_threshold, law=law, title=title) if pngs else {}
        if hist and plot_force_stroke(hist, directory / "force_stroke.png", title=title,
                                      force_limit_N=force_limit_N) is not None:
            figures = {"force_stroke": "force_stroke.png", **figures}
        last = hist[-1] if hist else {}
        facts = [f"plies, bottom to top: {', '.join(lv.names)}",
                 f"transverse-strain flags: gap above {gap_threshold:+.0%}, compression below "
                 f"{compression_threshold:+.0%}",
                 f"thickness and fibre volume fraction: law '{law}', Vf0 = {vf0:g}, Vf_max = {vf_max:g}",
                 f"zeta against the tool curvature, reference "
                 f"'{(wrinkling_options or {}).get('reference', 'discrete')}'"]
        if last:
            facts.insert(0, f"final state: time {last.get('time_s', float('nan')):.4g} s, "
                            f"stroke {last.get('stroke_mm', float('nan')):.4g} mm, {len(hist)} increments")
            peak = {k: max(abs(float(r.get(k, 0.0))) for r in hist) for k in last if k.endswith("_force_N")}
            if peak:
                facts.insert(1, "peak forces: " + ", ".join(f"{k[:-8]} {v:.4g} N" for k, v in peak.items()))
        sections = [("force_stroke", "Tool force vs stroke"), ("formed_3d", "Formed part with the tools"),
                    ("shear", "Shear angle"), ("transverse", "Transverse strain"),
                    ("flags", "Gaps and compression"), ("thickness", "Thickness"), ("slip", "Inter-ply slip")]
        md = [f"# {title}", ""] + [f"- {f}" for f in facts]
        if trust:
            md += ["", "## Trust checks", ""] + [f"- {t}" for t in trust]
        md += ["", "## Summary per ply", "", summary_table(rows), ""]
        for key, heading in sections:
            if key in figures:
                md += [f"## {heading}", "", f"![{heading}]({figures[key]})", ""]
        md += ["## Draw-in", ""]
        if "draw_in" in figures:
            md += [f"![draw-in]({figures['draw_in']})", ""]
        md += [draw_in_table(rows), "", "## Definitions", ""] + [f"- {d}" for d in DEFINITIONS] + [""]
        paths.update(write_page(directory, "report", "\n".join(md), title))
        paths["json"].write_text(jsonio.dumps({"plies": rows, "options": opts}, indent=2))
        paths.update({k: directory / f for k, f in figures.items()})
    on_rank0(lv.comm, write)  # (figures on rank 0; an I/O error there is raised on every rank)
    return paths
