"""Task 2.1 the assignment's way: joint angles 2, 3 and 4 from the two camera images with OpenCV.

Each frame pair: threshold each marker's colour (inRange in HSV), dilate, take the blob's centre
from its moments, triangulate each marker from the two cameras (their K and extrinsics from
sim.cameras()), and read the angles off the directions between the markers. Prints the mean error
per joint beside armsight's own estimator on the same frames.

    python python/examples/task2_opencv.py [--frames N]
"""

import argparse

import cv2
import numpy as np

import armsight

# Hue ranges (OpenCV's 0..180) of the markers' colours (the orange target is at 21 - 22, between
# red and yellow); saturation and value at least 80 and 20.
HUES = {"yellow": [(26, 34)], "blue": [(115, 125)], "red": [(0, 5), (175, 180)]}


def centre(image_bgr, colour):
    """The blob's centre (px; pixel (i, j) has its centre at (i + 0.5, j + 0.5)), or None."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    mask = sum(cv2.inRange(hsv, (lo, 80, 20), (hi, 255, 255)) for lo, hi in HUES[colour])
    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] < 20:
        return None
    return np.array([m["m10"] / m["m00"] + 0.5, m["m01"] / m["m00"] + 0.5])


# Joint2, world frame (m): 4 m above joint1, which sits on the 0.5 m base.
JOINT2 = np.array([0.0, 0.0, 4.5])


def projection(camera):
    """The 3x4 projection matrix K [R | t] of a camera."""
    return camera["K"] @ camera["extrinsics"][:3]


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def angles(yellow, blue, red):
    """q2, q3, q4 from the markers' centres (world frame; joint1 is 0 in task 2.1).

    Joint2 stays at JOINT2. Each marker sits raised along its own frame's z (see the robot
    file): yellow 0.3 along z0 (which turns with q2 alone) from joint2, blue 0.2 and red 2.95
    along link2 (z2) from joint4. So red - blue runs along z2, joint4 = blue - 0.2 z2, and
    link1 (z1) runs from joint2 to joint4.
    """
    z2 = (red - blue) / np.linalg.norm(red - blue)
    z1 = (blue - 0.2 * z2) - JOINT2
    z1 /= np.linalg.norm(z1)
    z0 = (yellow - JOINT2) / 0.3
    # z1 = (s2 c3, -s3, c2 c3) alone loses q2 as link1 nears the horizontal (c3 -> 0); the bend
    # at joint4 gives link1's other axes, scaled by |sin q4|: x1 = (c2, 0, -s2) and
    # y1 = (s2 s3, c3, c2 s3), up to a sign: the one that agrees with z0 = (s2, 0, c2).
    x1 = np.cross(np.cross(z1, z2), z1)
    if np.dot([-x1[2], x1[0]], [z0[0], z0[2]]) < 0:
        x1 = -x1
    y1 = np.cross(z1, x1)
    q2 = np.arctan2(z1[0] - x1[2], z1[2] + x1[0])
    s2, c2 = np.sin(q2), np.cos(q2)
    q3 = np.arctan2(-z1[1] + s2 * y1[0] + c2 * y1[2], np.hypot(z1[0], z1[2]) + y1[1])
    local = (rot_y(q2) @ rot_x(q3)).T @ z2  # link2 in link1's frame: (s4, 0, c4)
    q4 = np.arctan2(local[0], local[2])
    return np.array([q2, q3, q4])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frame pairs to estimate")
    args = parser.parse_args()

    with armsight.Sim("vision1") as sim:
        p1, p2 = (projection(c) for c in sim.cameras())
        ours, theirs, skipped = [], [], 0
        for _ in range(args.frames):
            sim.step_frame()
            im1, im2 = sim.images(bgr=True)
            truth = sim.truth()["angles"][1:]  # at the instant the images show
            points = {}
            for colour in HUES:
                c1, c2 = centre(im1, colour), centre(im2, colour)
                if c1 is None or c2 is None:
                    break
                x = cv2.triangulatePoints(p1, p2, c1.reshape(2, 1), c2.reshape(2, 1))
                points[colour] = (x[:3] / x[3]).ravel()
            if len(points) < len(HUES):
                skipped += 1  # a marker hidden from one camera: this simple way has no answer
                continue
            ours.append(np.abs(angles(points["yellow"], points["blue"], points["red"]) - truth))
            theirs.append(np.abs(sim.estimate()["angles"][1:] - truth))

    ours, theirs = np.mean(ours, axis=0), np.mean(theirs, axis=0)
    print(f"{args.frames} frame pairs of vision1, {skipped} with a marker hidden from a camera")
    print("mean abs error (rad)   joint2   joint3   joint4")
    print("OpenCV, this script   " + "".join(f"{e:9.4f}" for e in ours))
    print("armsight's estimator  " + "".join(f"{e:9.4f}" for e in theirs))


if __name__ == "__main__":
    main()
