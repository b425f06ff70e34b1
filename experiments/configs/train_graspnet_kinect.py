"""Paper AVN training on GraspNet-1Billion, kinect frames (see train_graspnet.py)."""

from experiments.configs import train_graspnet as _base


def get_config(arg: str = ""):
  del arg
  return _base.get_config("kinect")
