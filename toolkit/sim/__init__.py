"""The simulated bench (thesis chapters 5 and 6): the RAVEN II stand-in and its error model.

The pybullet world, cameras and ablation arrive with the rest of the bench; what is here
already runs without pybullet.
"""

from .error_model import CableState, ErrorModel

__all__ = ["CableState", "ErrorModel"]
