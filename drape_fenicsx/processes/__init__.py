"""Forming processes: segmented stamps (the NCF paper), diaphragm / vacuum forming
(the membrane-preforming report sec. 2-4) and wrinkle control with corner forces, springs and holders plus the
parameter sweep of the membrane-preforming report sec. 6 (zeta against the control parameter).

The pieces plug into ``FormingModel`` through three small hooks:

* ``Tool.layers``: a tool that acts on some layers of a stack only (foam guiding a diaphragm);
* ``DirichletCondition.nodal_value``: per-node prescribed displacements (a frame rotating
  about its hinge);
* ``FormingModel(extras=[...])``: terms (``drape_fenicsx.terms.Term``) built on the model by
  ``build(model)``, which sets their ``residual``; their hooks follow the increments (vacuum on
  one layer, nodal springs and forces at the blank corners).
"""

from drape_fenicsx.processes.diaphragm import (MEMBRANE_REPORT_VACUUM_RAMP, FrameRotation, LayerPressure,
                                               diaphragm_layers, frame_condition)
from drape_fenicsx.processes.stamps import stamp, stamp_positions, stamp_travel_table, start_order
from drape_fenicsx.processes.wrinkle_control import (NodalForces, NodalSprings, corner_blank_holders,
                                                     corner_nodes, corner_springs, corner_forces)
from drape_fenicsx.processes.sweep import parameter_sweep, plot_sweep

__all__ = ["MEMBRANE_REPORT_VACUUM_RAMP", "FrameRotation", "LayerPressure", "diaphragm_layers", "frame_condition",
           "stamp", "stamp_positions", "stamp_travel_table", "start_order", "NodalForces", "NodalSprings",
           "corner_blank_holders", "corner_nodes", "corner_springs", "corner_forces", "parameter_sweep",
           "plot_sweep"]
