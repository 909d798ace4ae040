"""Tooling: the double-dome benchmark tools and triangulated (STL) tools.

* ``primitives``: new signed-distance shapes (``DoubleDome``, ``Dilated``,
  ``RoundDifference``, ``RoundIntersection``), UFL and numpy from one formula.
* ``double_dome``: ``DoubleDomeGeometry`` - punch, die and blank holder of the double-dome
  benchmark (approximate geometry inside the public 270 x 470 x 60 mm die envelope).
* ``mesh_tool``: ``TriangulatedShape`` (STL / in-memory triangulation, closest-point
  fields refreshed during the solve) and ``tessellate`` / ``shape_to_stl`` to write any
  analytic shape as an STL.

Their case-file tables (``double_dome``, ``dilated``, ``round_difference``,
``round_intersection``, ``stl``) are specs of ``drape_fenicsx.case.shapes``.
"""

from drape_fenicsx.tooling.primitives import Dilated, DoubleDome, PeanutProfile, RoundDifference, RoundIntersection
from drape_fenicsx.tooling.double_dome import DoubleDomeGeometry
from drape_fenicsx.tooling.mesh_tool import (TriangulatedShape, chord_error, shape_to_stl,
                                             tessellate, tessellated_shape, write_stl)

__all__ = ["Dilated", "DoubleDome", "DoubleDomeGeometry", "PeanutProfile", "RoundDifference", "RoundIntersection",
           "TriangulatedShape", "chord_error", "shape_to_stl", "tessellate", "tessellated_shape", "write_stl"]
