"""Gymnasium's usual loop on armsight/Reach-v0: random actions, the state observation.

    python python/examples/random_agent.py [--steps N]
"""

import argparse

import gymnasium
import numpy as np

import armsight.gym  # noqa: F401  (registers armsight/Reach-v0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100, help="environment steps")
    args = parser.parse_args()

    env = gymnasium.make("armsight/Reach-v0", obs="state")
    obs, info = env.reset(seed=0)
    rewards = []
    for _ in range(args.steps):
        action = env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if terminated or truncated:
            obs, info = env.reset()
    env.close()
    print(
        f"{args.steps} steps: mean reward {np.mean(rewards):.3f} "
        f"(minus the distance to the target, m), last distance {info['distance']:.3f} m"
    )


if __name__ == "__main__":
    main()
