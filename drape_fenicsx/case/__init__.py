"""Case files (TOML): the schema, one loader and one builder from a case to a run.

Units: mm, N, s, MPa, degrees Celsius; every key carries its unit in its name
(``thickness_mm``, ``speed_mm_s``, ``force_N`` ...). Angles are in degrees. The one textile
exception is ``areal_weight_g_m2`` (g/m^2).

=====================  ================================================================
module                 what
=====================  ================================================================
``base``               ``Strict`` tables, tagged unions, pydantic errors -> ``CaseError``
``materials``          ``[materials.<name>]``: one spec per ``type`` (woven, UD, NCF, rubber)
``shapes``             tool ``shape`` tables (primitives, composites, double dome, STL)
``interfaces``         ``[tools.interface]`` / ``[interfaces.ply_ply]`` laws
``temperature``        ``[temperature]`` of the blank
``schema``             ``Case`` and its tables (mesh, plies, tools, process, solver, output)
``loader``             ``load_case(path)`` / ``parse_case(data, file)`` and cross-checks
``build``              ``build_simulation(case)``: blank, tools, model, solver, stepping, run
=====================  ================================================================

Every spec has a ``build()`` that returns the engine object; ``case.updated({"mesh.element_size_mm":
20})`` gives a changed copy validated like the file. See ``demos/hemisphere.toml`` for a complete,
commented example.
"""

from drape_fenicsx.case.base import UNITS, Strict, read_toml, validate
from drape_fenicsx.case.loader import load_case, parse_case
from drape_fenicsx.case.materials import MATERIAL_SPECS
from drape_fenicsx.case.schema import Case

# the name the calibration and diagnosis schemas import (they share the validation path)
_validate = validate

__all__ = ["MATERIAL_SPECS", "UNITS", "Case", "Strict", "load_case", "parse_case", "read_toml", "validate"]
