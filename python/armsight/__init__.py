"""armsight from Python: a robot-vision simulator of a 4-joint arm watched by two cameras.

``armsight.Sim`` steps the same headless app that ``armsight run`` runs: physics, both cameras
rendered into images, segmentation, triangulation, joint estimation and, in follow scenarios, the
closed loop. Read both cameras' images as numpy arrays, the cameras' OpenCV calibration, the truth
and armsight's own estimate; drive the joints by hand; move the target.

Positions are in the world frame (z up, the base at the origin; joint1 sits 0.5 m above it), the
frame of ``timeseries.csv``; ``fk`` and ``ik`` work in the frame of joint1, as the command line
does, unless ``world=True``.

    >>> import armsight
    >>> with armsight.Sim("vision1") as sim:
    ...     sim.step_frame()
    ...     left, right = sim.images()
"""

from armsight._armsight import Sim, __version__, fk, ik, scenarios

__all__ = ["Sim", "fk", "ik", "scenarios", "__version__"]
