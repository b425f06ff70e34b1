"""Device augmentation against its host twin (cv2 crop + resize, numpy colour jitter).

Tolerances: cv2's INTER_LINEAR rounds its bilinear weights to 11 bits and the device
computes in float32 and rounds once, so a resized pixel differs by at most 1 grey level;
the colour jitter (factors <= 1.2 each) can carry that to at most 2 levels, and the host
computes the jitter in float64, the device in float32. K, depth and pose are the host's
own arrays on both paths, so the ground-truth AVH is exactly equal.
"""

import dataclasses

import cv2
import jax
import numpy as np
from test_pipeline import LABELS, NET_WH, config_for, mini_dataset, take  # noqa: F401 (fixture)

from graspjax import geometry as geo
from graspjax.avn import labels as L
from graspjax.data import augment as A
from graspjax.data import pipeline as P


def random_box(rng, src_wh):
  sw, sh = src_wh
  w, h = int(rng.integers(4, sw + 1)), int(rng.integers(4, sh + 1))
  return int(rng.integers(0, sw - w + 1)), int(rng.integers(0, sh - h + 1)), w, h


def test_host_K_is_bit_for_bit_the_geometry_function():
  rng = np.random.default_rng(0)
  for _ in range(200):
    K = geo.intrinsics_matrix(*rng.uniform(50, 1200, 4))
    src = (int(rng.integers(64, 1400)), int(rng.integers(48, 800)))
    box, out = random_box(rng, src), (int(rng.integers(16, 512)), int(rng.integers(16, 400)))
    np.testing.assert_array_equal(
      A.crop_resize_intrinsics_numpy(K, box, out),
      np.asarray(geo.crop_resize_intrinsics(K, box, out)),
    )


def test_crop_resize_matches_cv2_within_one_level():
  rng = np.random.default_rng(1)
  ones = np.ones((1, 3), np.float32)
  for _ in range(25):  # shrinking and enlarging crops, boxes touching the borders
    src = (int(rng.integers(40, 200)), int(rng.integers(30, 150)))
    img = rng.integers(0, 256, (src[1], src[0], 3)).astype(np.uint8)
    box, out = random_box(rng, src), (int(rng.integers(8, 160)), int(rng.integers(8, 120)))
    x0, y0, w, h = box
    ref = cv2.resize(img[y0 : y0 + h, x0 : x0 + w], out, interpolation=cv2.INTER_LINEAR)
    got = np.asarray(A.augment_images(img[None], np.asarray([box], np.int32), ones, out))[0]
    assert got.shape == ref.shape and got.dtype == np.uint8
    assert np.abs(got.astype(int) - ref).max() <= 1, (src, box, out)
  # the whole image at its own size, factors 1: unchanged
  same = np.asarray(A.augment_images(img[None], np.asarray([[0, 0, *src]], np.int32), ones, src))[0]
  np.testing.assert_array_equal(same, img)


def test_colour_jitter_matches_the_host_jitter():
  rng = np.random.default_rng(2)
  for _ in range(10):
    img = rng.integers(0, 256, (37, 53, 3)).astype(np.uint8)
    factors = A.jitter_factors(rng, 0.3)
    host = P.apply_colour_jitter(img, factors)
    dev = np.asarray(jax.jit(A.colour_jitter)(img.astype(np.float32), factors.astype(np.float32)))
    assert np.abs(host.astype(int) - dev).max() <= 1
  np.testing.assert_array_equal(
    P.colour_jitter(img, np.random.default_rng(5), 0.3),
    P.apply_colour_jitter(img, A.jitter_factors(np.random.default_rng(5), 0.3)),
  )


def test_device_augmented_view_equals_its_host_twin(mini_dataset):  # noqa: F811
  """Same seed, same records: the device path's crop boxes are the host path's, its image
  is the host's within the stated rounding and the AVH rasterised from its K is exact."""
  host_cfg = config_for(mini_dataset, colour_jitter=0.2)
  dev_cfg = dataclasses.replace(host_cfg, augment="device")
  step = jax.jit(
    lambda b: (A.apply(b, NET_WH)["rgb"], L.avh_from_batch(A.apply(b, NET_WH), LABELS))
  )
  for host, dev in zip(
    take(P.make_train_iterator(host_cfg, LABELS, mesh=None), 2),
    take(P.make_train_iterator(dev_cfg, LABELS, mesh=None), 2),
  ):
    assert dev["rgb"].shape == (4, 90, 160, 3) and dev["crop"].shape == (4, 4)
    assert set(dev) == set(host) | {"crop", "jitter"}
    for k in host:
      if k != "rgb":
        np.testing.assert_array_equal(host[k], dev[k], err_msg=k)
    assert not np.allclose(dev["jitter"], 1.0)  # jitter really drawn
    rgb, avh = step(dev)
    diff = np.abs(np.asarray(rgb).astype(int) - host["rgb"])
    assert diff.max() <= 2 and diff.mean() < 0.5, (diff.max(), diff.mean())
    np.testing.assert_array_equal(np.asarray(avh), np.asarray(L.avh_from_batch(host, LABELS)))
    assert np.asarray(avh).sum() > 0
  # eval: centred full crop, no jitter
  ev = next(
    P.make_eval_iterator(dataclasses.replace(dev_cfg, batch_size=2), "train", LABELS, mesh=None)
  )
  np.testing.assert_array_equal(ev["crop"], [[0, 0, 160, 90]] * 2)
  np.testing.assert_array_equal(ev["jitter"], np.ones((2, 3), np.float32))
