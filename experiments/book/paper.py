"""The paper's numbers (Gou et al., ICRA 2021), as the results book quotes them.

Table I gives AP, AP0.8 and AP0.4 per method on GraspNet-1Billion's seen, similar ("unseen"
in the paper) and novel test splits, RealSense / Kinect; Table II the cross-camera AP of
Fang et al. and RGBD-Grasp; Tables III and IV the UR5 trials. The paper does not state the
standard deviation of its depth noise.
"""

from __future__ import annotations

SPLITS = ("seen", "similar", "novel")
CAMERAS = ("realsense", "kinect")

# method -> camera -> split -> (AP, AP0.8, AP0.4)
TABLE_I: dict[str, dict[str, dict[str, tuple[float, float, float]]]] = {
  "Random": {
    "realsense": {"seen": (10.87, 12.97, 9.66), "similar": (10.45, 12.22, 8.94), "novel": (4.90, 5.76, 2.87)},
    "kinect": {"seen": (11.44, 13.43, 10.01), "similar": (11.10, 12.98, 9.76), "novel": (5.54, 6.76, 3.16)},
  },
  "GG-CNN": {
    "realsense": {"seen": (15.48, 21.84, 10.25), "similar": (13.26, 18.37, 4.62), "novel": (5.52, 5.93, 1.86)},
    "kinect": {"seen": (16.89, 22.47, 11.23), "similar": (15.05, 19.76, 6.19), "novel": (7.38, 8.78, 1.32)},
  },
  "Chu et al.": {
    "realsense": {"seen": (15.97, 23.66, 10.80), "similar": (15.41, 20.21, 7.06), "novel": (7.64, 8.69, 2.52)},
    "kinect": {"seen": (17.59, 24.67, 12.74), "similar": (17.36, 21.64, 8.86), "novel": (8.04, 9.34, 1.76)},
  },
  "Fang et al.": {
    "realsense": {"seen": (27.56, 33.43, 16.95), "similar": (26.11, 34.18, 14.23), "novel": (10.55, 11.25, 3.98)},
    "kinect": {"seen": (29.88, 36.19, 19.31), "similar": (27.84, 33.19, 16.62), "novel": (11.51, 12.92, 3.56)},
  },
  "Fang et al. with noise": {
    "realsense": {"seen": (22.35, 27.96, 12.23), "similar": (21.12, 28.38, 11.23), "novel": (7.23, 8.02, 2.52)},
    "kinect": {"seen": (24.35, 30.34, 14.24), "similar": (21.34, 27.90, 12.30), "novel": (8.10, 9.87, 2.23)},
  },
  "RGBD-Grasp with noise": {
    "realsense": {"seen": (26.34, 32.78, 15.84), "similar": (27.01, 35.35, 15.10), "novel": (10.95, 11.15, 4.53)},
    "kinect": {"seen": (28.98, 35.91, 18.40), "similar": (29.01, 34.21, 17.32), "novel": (11.64, 12.62, 4.68)},
  },
  "RGBD-Grasp": {
    "realsense": {"seen": (27.98, 33.47, 17.75), "similar": (27.23, 36.34, 15.60), "novel": (12.25, 12.45, 5.62)},
    "kinect": {"seen": (32.08, 39.46, 20.85), "similar": (30.40, 37.87, 18.72), "novel": (13.08, 13.79, 6.01)},
  },
}

# (method, train camera, test camera) -> AP (seen, similar, novel)
CROSS: dict[tuple[str, str, str], tuple[float, float, float]] = {
  ("Fang et al.", "kinect", "kinect"): (29.88, 27.84, 11.51),
  ("Fang et al.", "realsense", "kinect"): (22.00, 21.52, 8.40),
  ("Fang et al.", "realsense", "realsense"): (27.56, 26.11, 10.55),
  ("Fang et al.", "kinect", "realsense"): (20.19, 18.97, 7.97),
  ("RGBD-Grasp", "kinect", "kinect"): (32.08, 30.40, 13.08),
  ("RGBD-Grasp", "realsense", "kinect"): (27.25, 26.54, 11.25),
  ("RGBD-Grasp", "realsense", "realsense"): (27.98, 27.23, 12.25),
  ("RGBD-Grasp", "kinect", "realsense"): (26.65, 27.81, 13.15),
}

# the UR5 trials: (successes, attempts)
ROBOT_SINGLE = (165, 180)  # 9 objects x 20 attempts, 91.67 %
ROBOT_CLUTTER = (41, 45)  # 6 scenes: 41 objects removed in 45 attempts, 91.1 %


def mean_ap(method: str, camera: str) -> float:
  """The mean of the three splits' AP of a Table I row."""
  return sum(TABLE_I[method][camera][s][0] for s in SPLITS) / len(SPLITS)
