"""Paper AVN training on GraspNet-1Billion, realsense frames (see train_graspnet.py)."""

from experiments.configs import train_graspnet as _base


def get_config(arg: str = ""):
  del arg
  return _base.get_config("realsense")
