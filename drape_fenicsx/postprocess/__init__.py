"""Per-ply outputs of a forming run: defect fields, formed-shape files, figures, report, export.

Every function takes the ``FormingModel`` (its ``.ply`` a ``Ply`` - treated as one layer - or
a ``Laminate``), evaluates at the current displacement and returns DOLFINx Functions and/or
numpy arrays. All are collective (call them on every rank); reductions run over owned
cells / nodes only, so results do not depend on the number of ranks. Compiled expressions
and output Functions are kept per model (``layers.cache``): the first call compiles, later
calls only evaluate.

Modules (one concept each; the package exports their main functions - the draw-in and zeta
functions are ``measure_draw_in`` / ``evaluate_wrinkling`` so that they do not shadow the modules):

* ``fields``    shear angle, deformed fibre directions, transverse Green-Lagrange strain with
                gap / compression flags, thickness and fibre volume fraction from the area
                change (area-locking packing limit), inter-ply slip (accumulated, net) and
                ply-ply contact state;
* ``wrinkling`` the wrinkling parameter zeta from nodal principal curvatures against the tool's;
* ``draw_in``   deformed outline against the initial one in plan view, per ply and outline edge
                (the one draw-in of the package: summary.json, fields and report use it);
* ``gather``    the one path from distributed arrays to a triangle mesh on rank 0;
* ``vtu``       formed plies as VTU / PVD / STL files (meshio), the field set they carry;
* ``series``    per-ply time series (``write_ply_fields``: a PVD index of VTU files per ply);
* ``export``    per-element fibre angles and thickness on the deformed mesh as CSV and an
                Abaqus include (*DISTRIBUTION / *ORIENTATION per ply), with readers, and the
                formed VTU / STL of every ply;
* ``render``    figures: one panel per ply, the formed part with the tools, outlines;
* ``page``      Markdown -> HTML with one stylesheet (every report of the package);
* ``report``    the forming report: summary table, figures, definitions;
* ``compare``   two results folders side by side (``drape compare``);
* ``layers``    the shared per-ply bookkeeping.

Integration into a run (``drape_fenicsx/simulation.py``). With ``from drape_fenicsx import
postprocess as pp`` and ``out`` the results folder:

1. After every accepted increment, i.e. after ``model.accept()`` (which refreshes the
   bending curvatures and calls ``ply_contact.update_fields(); ply_contact.record()`` - the
   accumulated slip and the contact pressure used here come from that) and on the same
   increments as ``Simulation.write_fields`` (``output_every``), also at t = 0 before the
   first increment::

       pp.write_ply_fields(model, out / "plies", model.time)

2. At the end of the run (also when it failed, for the last converged state)::

       pp.close_ply_fields(model)
       pp.write_report(model, out, history=simulation.history, title=simulation.title)
       pp.export_structural(model, out / "structural")

   ``write_report`` adds report.md / report.html / report_summary.json and the PNGs;
   ``export_structural`` writes structural.csv, structural.inp and the formed ply_<name>.vtu /
   .stl. Their per-ply summary (``pp.ply_summary(model)``) goes into summary.json under "plies".
3. Options a case file may expose: gap / compression thresholds (0.25 / -0.10), Vf0 (0.6),
   Vf_max (0.907), thickness law ("compaction" | "volume"), wrinkling reference
   ("discrete" | "analytic") and free-node policy ("nearest" | "exclude" | "flat"),
   corner angle of the draw-in outline edges (20 deg), Abaqus material names and section kind.

Units: mm, N, s, MPa; angles in degrees; curvatures and zeta in 1/mm.
"""

from drape_fenicsx.postprocess.draw_in import PlyDrawIn, measure_draw_in
from drape_fenicsx.postprocess.export import (ElementTable, element_table, export_structural, read_abaqus, read_csv,
                                              write_abaqus, write_csv)
from drape_fenicsx.postprocess.fields import (all_fields, cell_state, contact_state, fibre_directions, interply_slip,
                                              layer_statistics, shear_angle, thickness_and_vf, transverse_strain)
from drape_fenicsx.postprocess.gather import PlyMesh, StackMesh, gather_stack
from drape_fenicsx.postprocess.report import ply_summary, plot_force_stroke, render_figures, write_report
from drape_fenicsx.postprocess.series import PlyFieldWriter, close_ply_fields, write_ply_fields
from drape_fenicsx.postprocess.vtu import gather_formed, read_ply, write_formed
from drape_fenicsx.postprocess.wrinkling import Wrinkling, evaluate_wrinkling, wrinkling_parameter

__all__ = [
    "PlyDrawIn", "measure_draw_in", "ElementTable", "element_table", "export_structural", "read_abaqus", "read_csv",
    "write_abaqus", "write_csv", "all_fields", "cell_state", "contact_state", "fibre_directions", "interply_slip",
    "layer_statistics", "shear_angle", "thickness_and_vf", "transverse_strain", "ply_summary", "plot_force_stroke",
    "render_figures", "write_report", "PlyMesh", "StackMesh", "gather_stack",
    "gather_formed", "read_ply", "write_formed", "PlyFieldWriter", "close_ply_fields", "write_ply_fields", "Wrinkling",
    "evaluate_wrinkling", "wrinkling_parameter",
]
