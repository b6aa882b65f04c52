"""delens: deformable lenses actuated by dielectric elastomers.

The model is that of "Computational model of deformable lenses actuated by dielectric
elastomers", J. Appl. Phys. 114, 104104 (2013), in the dimensionless form of MODEL.md.
"""

from delens.design import Design
from delens.solver import (
    FailureLimit,
    Settings,
    State,
    characteristic_curve,
    equilibrium,
    failure_limit,
    rest_state,
)

__version__ = "0.1.0"
__all__ = ["Design", "FailureLimit", "Settings", "State", "characteristic_curve", "equilibrium", "failure_limit", "rest_state", "__version__"]
