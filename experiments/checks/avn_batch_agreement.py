"""Does one batched AVN call give the per-frame AVHs bit for bit? (the dump path)

  python experiments/checks/avn_batch_agreement.py RUN DATASET [--camera realsense] [--scene 100] [--frames 4]

Runs the trained AVN of RUN on FRAMES frames of one scene, once per frame (what
``graspjax dump`` does) and once as one batch, and prints the largest difference.
"""

from __future__ import annotations

import argparse
import json

import jax.numpy as jnp
import numpy as np

from graspjax import inference
from graspjax.avn import losses
from graspjax.data import frames as frames_lib
from graspjax.data.graspnet import GraspNetDataset


def main() -> None:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("run")
  p.add_argument("dataset")
  p.add_argument("--camera", default="realsense")
  p.add_argument("--scene", type=int, default=100)
  p.add_argument("--frames", type=int, default=4)
  a = p.parse_args()
  model = inference.load_model(a.run)
  ds = GraspNetDataset(a.dataset, a.camera)
  wh = tuple(model.config.data.image_wh)
  views = [frames_lib.network_frame(ds.rgb(a.scene, f), ds.depth(a.scene, f), ds.camK(a.scene), wh,
                                   model.config.data.frame)
           for f in ds.frame_ids(a.scene)[: a.frames]]
  single = [np.asarray(model.predict_avh(*v)) for v in views]
  batch = {k: jnp.asarray(np.stack([v[i] for v in views])) for i, k in enumerate(("rgb", "depth", "K"))}
  batched = np.asarray(losses.avh_scores(model.apply(batch), model.config.loss))
  print(json.dumps({"frames": len(views),
                    "bit_identical": [bool(np.array_equal(s, b)) for s, b in zip(single, batched)],
                    "max_abs_diff": max(float(np.abs(s - b).max()) for s, b in zip(single, batched))}))


if __name__ == "__main__":
  main()
