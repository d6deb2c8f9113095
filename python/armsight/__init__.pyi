from armsight._armsight import Sim as Sim
from armsight._armsight import __version__ as __version__
from armsight._armsight import fk as fk
from armsight._armsight import ik as ik
from armsight._armsight import scenarios as scenarios

__all__ = ["Sim", "fk", "ik", "scenarios", "__version__"]
