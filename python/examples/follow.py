"""A controller of one's own in Python: the end effector follows the target, steered only by what
vision makes of the images (armsight's joint estimate and its located target), beside armsight's
own controller on the same path.

Each frame pair: the estimate is of frames taken a few steps ago, so it is carried to now by what
this controller commanded since; the target, located by vision, is carried to now at the speed
it was last seen moving. Then a damped least-squares step towards it (armsight.fk and a Jacobian
by finite differences), at most 1.5 rad/s per joint, is commanded with sim.command. Prints the RMS
distance to the target over the frames whose target is in reach (judged with armsight.ik, after
the first 5 s).

    python python/examples/follow.py [--seconds S] [--scenario ik-follow-all4]
"""

import argparse

import numpy as np

import armsight

DAMPING = 0.05  # damped least squares (m): keeps steps small near singular poses
SPEED = 1.5  # rad/s at most, so that the motors keep up and the cameras follow
REACH = 0.5  # m: the Jacobian is a local model; aim at most this far each frame


def end_effector(q):
    return armsight.fk(q, world=True)["end_effector"]


def jacobian(q, h=1e-6):
    base = end_effector(q)
    return np.column_stack(
        [(end_effector(q + h * np.eye(len(q))[i]) - base) / h for i in range(len(q))]
    )


def in_reach_rms(sim, distances):
    """Adds this frame's distance if its target is in reach after 5 s (the truth: for the score)."""
    truth = sim.truth()
    if truth["time"] >= 5.0 and armsight.ik(truth["target"], world=True)["reachable"]:
        distances.append(np.linalg.norm(truth["end_effector"] - truth["target"]))


def follow(scenario, seconds):
    distances = []
    with armsight.Sim(scenario) as sim:
        lower, upper = np.array(sim.joint_limits).T
        period = sim.dt * sim.steps_per_frame
        most = SPEED * period
        q_cmd = np.zeros(len(lower))
        sim.command(q_cmd)
        sent = [(0.0, q_cmd)]  # (sim time, command) of the last few commands
        target, seen = None, None
        while sim.time < seconds:
            sim.step_frame()
            estimate = sim.estimate()
            then = estimate["time"]
            # Now: the estimate at its frames' instant, moved on by what was commanded since.
            q = estimate["angles"] + q_cmd - [c for t, c in sent if t <= then + 1e-9][-1]
            located = sim.located_target()
            if located is not None:
                speed = (located - seen[0]) / (then - seen[1]) if seen else np.zeros(3)
                seen = (located, then)
                target = located + speed * (sim.time + period - then)
            if target is not None:
                error = target - end_effector(q)
                error *= min(1.0, REACH / np.linalg.norm(error))
                j = jacobian(q)
                step = j.T @ np.linalg.solve(j @ j.T + DAMPING**2 * np.eye(3), error)
                step *= min(1.0, most / np.max(np.abs(step)))
                q_cmd = np.clip(q + step, lower, upper)
                sim.command(q_cmd)
                sent = sent[-10:] + [(sim.time, q_cmd)]
            in_reach_rms(sim, distances)
    return distances


def built_in(scenario, seconds):
    distances = []
    with armsight.Sim(scenario) as sim:
        while sim.time < seconds:
            sim.step_frame()
            in_reach_rms(sim, distances)
    return distances


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds to run")
    parser.add_argument("--scenario", default="ik-follow-all4", help="a follow scenario")
    args = parser.parse_args()
    for who, run in (("this script", follow), ("armsight's controller", built_in)):
        d = run(args.scenario, args.seconds)
        rms = float(np.sqrt(np.mean(np.square(d)))) if d else float("nan")
        print(f"{args.scenario}, {who}: {len(d)} frames in reach after 5 s, RMS distance {rms:.4f} m")


if __name__ == "__main__":
    main()
