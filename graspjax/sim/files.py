"""Where ``graspjax simulate`` writes a frame's results (shared by :mod:`.run` and :mod:`.success`)."""

from __future__ import annotations

from pathlib import Path


def frame_path(out, scene: int, camera: str, frame: int) -> Path:
  """``OUT/scene_XXXX/<camera>/NNNN.npz``."""
  return Path(out) / f"scene_{int(scene):04d}" / camera / f"{int(frame):04d}.npz"
