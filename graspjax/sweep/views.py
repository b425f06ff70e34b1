"""Dataset views the sweep's dumps read: the noise study's split of the network input from the
search.

:class:`SearchDepthView` is a dataset whose frames (RGB, depth, intrinsics, labels) are those of
one root, the ones the network sees, while the depth that FAS and its cell depths search comes
from another root holding the same scenes and frames (a clean copy beside a noisy one:
``noise_on=network`` or ``fas``, :class:`graspjax.sweep.schema.ExperimentConfig`). Passed to
:func:`graspjax.inference.dump` as its dataset, it supplies the two hooks the dump reads
(``search_depth`` and ``input_roots``).
"""

from __future__ import annotations

from pathlib import Path

from graspjax import inference
from graspjax.data.graspnet import GraspNetDataset


class SearchDepthView(GraspNetDataset):
  """The frames of ``root`` with the depth FAS searches read from ``search_root``.

  Args:
    root: the dataset the network reads (and whose frames are dumped).
    search_root: a dataset of the same scenes, frames, image sizes and intrinsics whose depth
      FAS and the cell depths read; its ``dataset.json`` digest is recorded in the dump's
      ``dump_config.json`` as ``inputs.search_dataset``.
    camera: the camera of both.
  """

  def __init__(self, root, search_root, camera: str = "kinect"):
    super().__init__(root, camera)
    self.search = GraspNetDataset(search_root, camera)

  def __repr__(self):
    return (f"SearchDepthView(root={str(self.root)!r}, search_root={str(self.search.root)!r}, "
            f"camera={self.camera!r})")

  def search_depth(self, scene: int, frame: int):
    """``(depth, K)`` of frame ``frame`` of ``search_root``: float32 ``(H, W)`` metres (0 =
    invalid) and its intrinsics, checked like any dumped frame
    (:func:`graspjax.inference.read_frame`)."""
    _, depth, K = inference.read_frame(self.search, scene, frame)
    return depth, K

  def input_roots(self) -> dict[str, Path]:
    """The folder this view reads besides :attr:`root`, by the name the dump records it under."""
    return {"search_dataset": self.search.root}
