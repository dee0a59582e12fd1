"""PyBullet Nao H25 backend: primitive-shape model, analytic leg IK, ZMP walking engine, sensing.

* :mod:`.model` - the H25 data and the URDF generator (shipped URDFs in ``data/``).
* :mod:`.kinematics` - forward kinematics, full-body CoM, analytic leg IK.
* :mod:`.swing` - re-planning swing-foot trajectory.
* :mod:`.engine` - :class:`NaoBulletBackend` (simulation, walking engine, sensing, pushes).
* :mod:`.reference` - nominal walking plan for tests, examples and benchmarks.
"""

from .engine import LEFT, RIGHT, BulletConfig, NaoBulletBackend
from .kinematics import Kinematics
from .model import load_model

__all__ = ["LEFT", "RIGHT", "BulletConfig", "Kinematics", "NaoBulletBackend", "load_model"]
