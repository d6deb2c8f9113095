"""Frame pairs per second through Python (Sim.step_frame + Sim.images) against the headless
command line (`armsight run`) on the same scenario, the two alternated in one run.

    python python/bench.py [--scenario vision2] [--seconds 20] [--rounds 3]

Both are timed from the app's building to the last frame pair (the command line's summary.json
`wall_s`, which leaves out loading the program and writing the reports).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

# The tests' folder in place of this one, whose armsight/ is the package's source without its
# compiled module: the installed package is the one to measure.
sys.path[0] = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tests")

import armsight  # noqa: E402
from conftest import armsight_binary  # noqa: E402


def through_cli(cli, scenario, seconds):
    with tempfile.TemporaryDirectory() as out:
        subprocess.run(
            [str(cli), "run", scenario, "--duration", str(seconds), "--quiet", "--out", out],
            check=True,
            capture_output=True,
        )
        with open(os.path.join(out, "summary.json")) as f:
            summary = json.load(f)
    return summary["captured_frames"] / summary["wall_s"]


def through_python(scenario, seconds):
    started = time.perf_counter()
    pairs = 0
    with armsight.Sim(scenario) as sim:
        while sim.time < seconds:
            sim.step_frame()
            sim.images()
            pairs += 1
    return pairs / (time.perf_counter() - started)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="vision2")
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds per run")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    cli = armsight_binary()
    figures = {"cli": [], "python": []}
    for round in range(args.rounds):
        figures["cli"].append(through_cli(cli, args.scenario, args.seconds))
        figures["python"].append(through_python(args.scenario, args.seconds))
        print(
            f"round {round + 1}: cli {figures['cli'][-1]:.1f}, "
            f"python {figures['python'][-1]:.1f} frame pairs/s",
            flush=True,
        )
    cli_median = statistics.median(figures["cli"])
    py_median = statistics.median(figures["python"])
    print(
        f"{args.scenario}, {args.seconds:g} sim s, {args.rounds} rounds: frame pairs per second, "
        f"median (min - max): cli {cli_median:.1f} ({min(figures['cli']):.1f} - "
        f"{max(figures['cli']):.1f}), python {py_median:.1f} ({min(figures['python']):.1f} - "
        f"{max(figures['python']):.1f}); python / cli {py_median / cli_median:.3f}"
    )


if __name__ == "__main__":
    main()
