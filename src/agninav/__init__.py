"""AgniNav: monocular local navigation across robot bodies.

A robot is described by its collision-relevant embodiment configuration c_e = (H_max, L1, L2, W/2)
(see :mod:`agninav.config`). Data flows one way through the sub-packages:
scene -> frames (:mod:`agninav.data`) -> labels (:mod:`agninav.labels`) -> model -> scan
(:mod:`agninav.scan`) -> planner -> command -> metrics.
"""

__version__ = "0.1.0"
