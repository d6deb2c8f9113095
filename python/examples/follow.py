"""A controller of one's own in Python: the end effector follows the target, steered only by what
vision makes of the images (armsight's joint estimate and its located target).

Each frame pair: the end effector's place at the estimated angles (armsight.fk), its Jacobian by
finite differences, a damped least-squares step towards the located target, clipped to what the
joints can move in a frame, commanded with sim.command. Prints the RMS distance to the target
over the frames whose target is in reach (judged with armsight.ik, after the first 5 s).

    python python/examples/follow.py [--seconds S] [--scenario ik-follow-all4]
"""

import argparse

import numpy as np

import armsight

DAMPING = 0.05  # damped least squares: keeps steps small near singular poses


def end_effector(q):
    return armsight.fk(q, world=True)["end_effector"]


def jacobian(q, h=1e-6):
    base = end_effector(q)
    return np.column_stack(
        [(end_effector(q + h * np.eye(len(q))[i]) - base) / h for i in range(len(q))]
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds to run")
    parser.add_argument("--scenario", default="ik-follow-all4", help="a follow scenario")
    args = parser.parse_args()

    with armsight.Sim(args.scenario) as sim:
        lower, upper = np.array(sim.joint_limits).T
        period = sim.dt * sim.steps_per_frame
        most = np.array(sim.joint_velocity_limits) * period
        q_cmd = np.zeros(len(lower))
        sim.command(q_cmd)
        target = None
        distances = []
        while sim.time < args.seconds:
            sim.step_frame()
            q = sim.estimate()["angles"]
            located = sim.located_target()
            target = located if located is not None else target
            if target is not None:
                error = target - end_effector(q)
                j = jacobian(q)
                step = j.T @ np.linalg.solve(j @ j.T + DAMPING**2 * np.eye(3), error)
                q_cmd = np.clip(q + np.clip(step, -most, most), lower, upper)
                sim.command(q_cmd)
            truth = sim.truth()
            if truth["time"] >= 5.0 and armsight.ik(truth["target"], world=True)["reachable"]:
                distances.append(np.linalg.norm(truth["end_effector"] - truth["target"]))

    rms = float(np.sqrt(np.mean(np.square(distances)))) if distances else float("nan")
    print(f"{args.scenario}: {len(distances)} frames in reach after 5 s, RMS distance {rms:.4f} m")


if __name__ == "__main__":
    main()
