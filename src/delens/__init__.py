"""delens: deformable lenses actuated by dielectric elastomers (J. Appl. Phys. 114, 2013)."""

from delens.design import Design

__version__ = "0.1.0"
__all__ = ["Design", "__version__"]
