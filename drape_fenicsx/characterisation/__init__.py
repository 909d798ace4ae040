"""Virtual characterisation tests run with the forming engine itself.

Each test builds a specimen ``Ply`` on its own mesh, loads it through ``DirichletCondition``
grips (and gravity for bending) in a ``FormingModel`` and solves it with ``FormingSolver``:
the material objects are the ones forming runs use, so a law calibrated on a virtual test is
the law the forming run sees.

* ``bias_extension``: +-45 deg specimen, clamped ends; force, zone shear angles, ideal kinematics.
* ``picture_frame``: rigid pin-jointed frame kinematics imposed on the boundary; force.
* ``cantilever``: strip under its own weight, large deflection; deflected midline, Peirce /
  ASTM D1388 bending length, image-based stiffness (the fibre-placement paper, section 3.3), heavy elastica.
"""

from drape_fenicsx.characterisation.bias_extension import (BiasExtensionResult, BiasExtensionTest,  # noqa: F401
                                                           ideal_force, ideal_shear_angle)
