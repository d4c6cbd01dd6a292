"""Toolkit for semi-automated, image-guided robotic ablation of brain-tumor residues.

Subpackages and modules follow the procedure's data flow (``docs/architecture.md``):
``geometry`` (polygons, planes, transforms, pinhole camera) and ``phantom`` (the ground-truth
cavity) come first; planning, imaging, reconstruction, the behavior tree, the simulator and the
robot interface build on them.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
