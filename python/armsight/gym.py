"""armsight as a Gymnasium environment: ``armsight/Reach-v0``, registered on import.

    >>> import gymnasium, armsight.gym
    >>> env = gymnasium.make("armsight/Reach-v0", obs="state")

Each step is one frame pair (a capture period, 1/30 s in the built-in scenarios). The action is
one velocity command per joint in [-1, 1], scaled to the joint's speed limit and integrated into
the commanded angle (held within the limits). The observation is both cameras' images
(``obs="images"``, a dict by camera name of (H, W, 3) uint8 RGB), or (``obs="state"``)
armsight's estimated joint angles and the target as vision located it (world frame, m; the last
place it was located while it is hidden). The reward is minus the true end effector's distance to
the true target (m) at the instant the observation shows. Needs ``pip install armsight[gym]``.
"""

from __future__ import annotations

import importlib.util
from typing import Any, Optional

import numpy as np

if importlib.util.find_spec("gymnasium") is None:
    raise ImportError(
        "armsight.gym needs gymnasium: pip install 'armsight[gym]' (or pip install gymnasium)"
    )

import gymnasium  # noqa: E402
from gymnasium import spaces  # noqa: E402

from armsight._armsight import Sim

__all__ = ["ReachEnv"]

#: The half-width of the box the located target is observed in (m), past any camera's view.
SCENE_M = 100.0

#: Frame pairs an episode lasts before it is truncated (10 sim seconds at 30 Hz).
MAX_EPISODE_STEPS = 300


class ReachEnv(gymnasium.Env):
    """Steer the arm's end effector onto the moving orange target, seen through two cameras.

    ``scenario`` is a follow scenario (one with a target; default ``ik-follow-all4``: all four
    joints free) or a scenario file; ``robot`` a robot description file; ``obs`` ``"images"`` or
    ``"state"``; ``render_mode`` ``"rgb_array"`` (both cameras side by side) or None.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        obs: str = "images",
        scenario: str = "ik-follow-all4",
        robot: Optional[str] = None,
        render_mode: Optional[str] = None,
    ) -> None:
        if obs not in ("images", "state"):
            raise ValueError(f"obs must be 'images' or 'state', got {obs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.obs_kind = obs
        self.render_mode = render_mode
        self.sim = Sim(scenario, robot=robot)
        if not self.sim.has_target:
            self.sim.close()
            raise ValueError(f"scenario {scenario} has no target to reach for")
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._period())}
        limits = np.array(self.sim.joint_limits, dtype=np.float64)
        self._lower, self._upper = limits[:, 0], limits[:, 1]
        self._speed = np.array(self.sim.joint_velocity_limits, dtype=np.float64)
        n = len(self.sim.joint_names)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        if obs == "images":
            self.observation_space = spaces.Dict(
                {
                    c["name"]: spaces.Box(0, 255, shape=(c["height"], c["width"], 3), dtype=np.uint8)
                    for c in self.sim.cameras()
                }
            )
        else:
            # The estimate keeps within the joints' limits; the target, within the scene.
            reach = np.full(3, SCENE_M)
            low = np.concatenate([self._lower, -reach])
            high = np.concatenate([self._upper, reach])
            self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._q = np.zeros(n)
        self._located = np.zeros(3)

    def _period(self) -> float:
        return self.sim.dt * self.sim.steps_per_frame

    def _observe(self) -> tuple[Any, dict[str, Any]]:
        located = self.sim.located_target()
        if located is not None:
            self._located = located
        truth = self.sim.truth()
        assert truth["target"] is not None, "a follow scenario has a target"
        distance = float(np.linalg.norm(truth["end_effector"] - truth["target"]))
        info = {
            "time": truth["time"],
            "distance": distance,
            "target_located": located is not None,
        }
        obs: Any
        if self.obs_kind == "images":
            obs = dict(zip(self.sim.camera_names, self.sim.images()))
        else:
            estimate = self.sim.estimate()
            assert estimate is not None, "a frame pair was just processed"
            obs = np.concatenate([estimate["angles"], self._located])
        return obs, info

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None
    ) -> tuple[Any, dict[str, Any]]:
        """Starts the scenario again (it is deterministic: ``seed`` seeds ``np_random`` only)."""
        super().reset(seed=seed)
        self.sim.reset()
        self._q = np.zeros(len(self.sim.joint_names))
        self._located = np.zeros(3)
        self.sim.command(self._q)
        self.sim.step_frame()
        return self._observe()

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Integrates the velocity command over one frame pair and steps to the next."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if a.shape != self._q.shape:
            raise ValueError(f"action must have shape {self._q.shape}, got {a.shape}")
        self._q = np.clip(self._q + a * self._speed * self._period(), self._lower, self._upper)
        self.sim.command(self._q)
        self.sim.step_frame()
        obs, info = self._observe()
        return obs, -info["distance"], False, False, info

    def render(self) -> Optional[np.ndarray]:
        """Both cameras' newest images side by side, (H, 2 W, 3) uint8 RGB."""
        if self.render_mode != "rgb_array":
            return None
        return np.concatenate(self.sim.images(), axis=1)

    def close(self) -> None:
        """Frees the simulation."""
        self.sim.close()


gymnasium.register(
    id="armsight/Reach-v0",
    entry_point="armsight.gym:ReachEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)
