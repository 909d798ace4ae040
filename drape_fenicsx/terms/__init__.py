"""Residual terms of a forming model (see ``base`` for the protocol they share).

=========================  ==================================  ==========================
term                       module                              name in ``model.terms``
=========================  ==================================  ==========================
``MembraneTerm``           ``terms/membrane.py``               ``membrane``
``GravityTerm``            ``terms/body.py``                   ``gravity``
``DampingTerm``            ``terms/body.py``                   ``damping``
``InertiaTerm``            ``terms/body.py``                   ``inertia``
``StageHoldTerm``          ``terms/body.py``                   ``stage_hold``
``PseudoTimeTerm``         ``terms/body.py``                   ``pseudo_time``
``ToolContact``            ``terms/tool_contact.py``           ``tool.<tool name>``
``FollowerPressureTerm``   ``terms/body.py``                   ``pressure``
``BendingOperator``        ``drape_fenicsx/bending_operator``  ``bending``
``PlyContact``             ``drape_fenicsx/ply_contact``       ``ply_contact``
process add-ons            ``drape_fenicsx/processes``         their own names
=========================  ==================================  ==========================
"""

from drape_fenicsx.terms.base import State, Term, assemble_sum
from drape_fenicsx.terms.body import (DampingTerm, FollowerPressureTerm, GravityTerm, InertiaTerm, PseudoTimeTerm,
                                     StageHoldTerm)
from drape_fenicsx.terms.membrane import MembraneTerm
from drape_fenicsx.terms.tool_contact import ToolContact, field_shapes, layer_mask

__all__ = ["DampingTerm", "FollowerPressureTerm", "GravityTerm", "InertiaTerm", "MembraneTerm", "PseudoTimeTerm",
           "StageHoldTerm", "State", "Term", "ToolContact", "assemble_sum", "field_shapes", "layer_mask"]
