"""Type stubs of armsight's native module (built from python/src/lib.rs)."""

import os
from types import TracebackType
from typing import Any, Literal, Optional, Sequence, Tuple, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

__all__ = ["Sim", "fk", "ik", "scenarios", "__version__"]

__version__: str

_FloatArray = npt.NDArray[np.float64]
_Image = npt.NDArray[np.uint8]
_PathLike = Union[str, "os.PathLike[str]"]
_Floats = Union[Sequence[float], npt.NDArray[Any]]

class _Camera(TypedDict):
    name: str
    K: _FloatArray
    """OpenCV intrinsics (3x3): fx, fy, cx, cy; pixel (i, j) has its centre at (i + 0.5, j + 0.5)."""
    extrinsics: _FloatArray
    """World to camera (4x4): x right, y down, z forward (OpenCV's convention)."""
    width: int
    height: int
    position: _FloatArray
    """The optical centre, world frame (m)."""

class _Joints(TypedDict):
    names: list[str]
    angles: _FloatArray
    velocities: _FloatArray
    commanded: _FloatArray

class _Truth(TypedDict):
    time: float
    angles: _FloatArray
    commanded: _FloatArray
    end_effector: _FloatArray
    target: Optional[_FloatArray]

class _Estimate(TypedDict):
    time: float
    angles: _FloatArray
    sigma: _FloatArray
    """Standard deviation per joint (rad); NaN for joints not estimated."""
    estimated: list[bool]
    residual_px: float
    markers_used: int

class _Detection(TypedDict):
    camera: str
    marker: str
    state: Literal["whole", "partial", "hidden"]
    centroid: Optional[Tuple[float, float]]
    area: int

class _EndEffector(TypedDict):
    from_angles: _FloatArray
    from_images: Optional[_FloatArray]

class _Forward(TypedDict):
    end_effector: _FloatArray
    markers: dict[str, _FloatArray]

class _Inverse(TypedDict):
    q: _FloatArray
    converged: bool
    reachable: bool
    residual_m: float
    iterations: int

@final
class Sim:
    """One simulated scenario: the arm, its two cameras and armsight's whole pipeline.

    ``scenario`` is a built-in name (``armsight.scenarios()``) or a scenario file; ``robot`` a
    robot description file (default: the built-in ivr2021); ``capture=False`` runs physics only.
    Bad input raises ``ValueError`` (a missing file ``FileNotFoundError``) with the command line's
    one-line message. A context manager: ``close()`` on exit.
    """

    def __new__(
        cls,
        scenario: Optional[_PathLike] = None,
        robot: Optional[_PathLike] = None,
        capture: bool = True,
    ) -> "Sim":
        """``scenario``: a built-in name or a file (None: ``"vision1"``)."""
    def close(self) -> None:
        """Ends the simulation and frees it; idempotent."""
    @property
    def closed(self) -> bool:
        """Whether ``close()`` was called (or the Sim broke)."""
    def __enter__(self) -> "Sim": ...
    def __exit__(
        self,
        exc_type: Optional[type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> bool: ...
    @property
    def scenario(self) -> str:
        """The scenario's name."""
    @property
    def joint_names(self) -> list[str]:
        """The joints' names, in order."""
    @property
    def joint_limits(self) -> list[Tuple[float, float]]:
        """Each joint's limits (rad), (lower, upper)."""
    @property
    def joint_velocity_limits(self) -> list[float]:
        """Each joint's speed limit (rad/s)."""
    @property
    def camera_names(self) -> list[str]:
        """The cameras' names, in order (empty without capture)."""
    @property
    def dt(self) -> float:
        """The physics timestep (s)."""
    @property
    def steps_per_frame(self) -> int:
        """Physics steps between two frame pairs."""
    @property
    def has_target(self) -> bool:
        """Whether the scenario has a target."""
    @property
    def capture(self) -> bool:
        """Whether the cameras render."""
    @property
    def time(self) -> float:
        """Sim time (s)."""
    @property
    def physics_step(self) -> int:
        """Physics steps since the start (or the last reset)."""
    @property
    def frame(self) -> Optional[int]:
        """The number of the newest frame pair (as in ``armsight run --save-frames``'s
        ``cameraK_NNNNNN.png``), or None before the first; from 0 at each reset."""
    @property
    def frames_processed(self) -> int:
        """Frame pairs estimated since the start (or the last reset)."""
    @property
    def frame_time(self) -> Optional[float]:
        """Sim time (s) the newest frame pair shows, or None before the first."""
    def record(
        self,
        path: Optional[_PathLike] = None,
        profile: Literal["foxglove", "ros2"] = "foxglove",
        images_every: int = 1,
        live: Optional[str] = None,
    ) -> None:
        """Records the run from now on into an MCAP file (replaced if it exists): Foxglove's
        schemas (``profile="foxglove"``) or ROS 2's (``"ros2"``), the images of every
        ``images_every``-th frame pair; ``live="host:port"`` also serves it to the Foxglove app.
        A reset ends the recording."""
    def stop_recording(self) -> Optional[str]:
        """Ends the recording, writing what is left; returns the file's path (None if none)."""
    @property
    def recording(self) -> bool:
        """Whether a recording is in progress."""
    @property
    def live_port(self) -> Optional[int]:
        """The live server's port while one serves (see ``record(live=...)``)."""
    def reset(self) -> None:
        """Starts the scenario again from its beginning: the same images and numbers again."""
    def step(self, n: int = 1) -> None:
        """Runs ``n`` physics steps (the GIL released; Ctrl+C raises KeyboardInterrupt)."""
    def step_frame(self) -> int:
        """Steps to the next frame pair processed (segmented and estimated); returns the steps."""
    def images(self, bgr: bool = False) -> Tuple[_Image, _Image]:
        """Both cameras' newest images, (height, width, 3) uint8 RGB, or BGR for OpenCV."""
    def cameras(self) -> list[_Camera]:
        """Per camera: name, K, extrinsics (world to camera), width, height, position."""
    def command(self, q: Optional[_Floats]) -> None:
        """Drives the joints by hand towards ``q`` (rad, within the limits), each at its speed
        limit, in place of the scenario or the controller; None hands them back."""
    def joints(self) -> _Joints:
        """The joints' true state now (ground truth)."""
    def truth(self, time: Optional[float] = None) -> _Truth:
        """The truth recorded at a capture instant (default: the newest frame pair's), as
        ``timeseries.csv`` writes it; kept for the last 300 frame pairs."""
    def target(self) -> Optional[_FloatArray]:
        """Where the target truly is now (world frame, m); None without a target."""
    def set_target(self, xyz: Optional[_Floats]) -> None:
        """Holds the target at ``xyz`` (world frame, m); None gives it back to its path."""
    def estimate(self) -> Optional[_Estimate]:
        """armsight's estimate from the newest frame pair; None before the first."""
    def detections(self) -> list[_Detection]:
        """Per camera and marker, what the newest estimate saw."""
    def end_effector(self) -> Optional[_EndEffector]:
        """The estimated end effector (world frame, m): from the angles and from the images."""
    def located_target(self) -> Optional[_FloatArray]:
        """Where vision located the target in the newest frame pair (world frame, m), or None."""

def fk(
    q: _Floats, robot: Optional[_PathLike] = None, world: bool = False
) -> _Forward:
    """_Forward kinematics, as ``armsight fk``: frame of joint1 unless ``world``."""

def ik(
    xyz: _Floats,
    freeze: Optional[Sequence[str]] = None,
    robot: Optional[_PathLike] = None,
    world: bool = False,
) -> _Inverse:
    """_Inverse kinematics, as ``armsight ik``: the closest pose within the limits, searched from
    starts all over the joint ranges; ``freeze`` names joints held at 0 (names or j1..j4)."""

def scenarios() -> list[str]:
    """The built-in scenarios' names."""
