"""grain input pipeline: batch contract, exact labels under crops, seeds, state, sharding."""

import dataclasses
import logging

import cv2
import jax
import numpy as np
import pytest
from test_labels_loop import loop_avh_table
from test_labels_tables import make_scene, write_layout

from graspjax import geometry as geo
from graspjax.avn import labels as L
from graspjax.data import pipeline as P
from graspjax.data import tables as T

SRC_WH = (160, 90)
K_SRC = geo.intrinsics_matrix(79.0, 79.0, 79.5, 44.5)
FRAMES = (0, 1, 2, 3)
MARK = np.asarray([0.02, 0.01, 0.55])  # a 3D point drawn as a bright dot into every frame
NET_WH = (64, 48)
LABELS = L.LabelConfig(grid=(12, 16), friction_threshold=0.6, visibility=True)


@pytest.fixture(scope="module")
def mini_dataset(tmp_path_factory):
  """Two train scenes in the GraspNet layout, 4 frames each, with grasp tables."""
  root = tmp_path_factory.mktemp("mini")
  for scene in (0, 1):
    rng = np.random.default_rng(10 + scene)
    ids, poses, labels, collisions, cams = make_scene(rng, num_objects=2, num_points=4)
    write_layout(root, ids, poses, labels, collisions, cams, frames=(0,), scene=scene)
    cam_dir = root / "scenes" / f"scene_{scene:04d}" / "kinect"
    np.save(cam_dir / "camK.npy", K_SRC)
    (cam_dir / "rgb").mkdir()
    (cam_dir / "depth").mkdir()
    for f in FRAMES:
      yy, xx = np.mgrid[0:SRC_WH[1], 0:SRC_WH[0]]
      rgb = np.stack([(xx * 1.5) % 200, (yy * 2.5) % 200, np.full_like(xx, 40 * f)], -1).astype(np.uint8)
      inv = np.linalg.inv(cams[f])
      u, v = np.asarray(geo.project(inv[:3, :3] @ MARK + inv[:3, 3], K_SRC))
      rgb[(xx - u) ** 2 + (yy - v) ** 2 <= 4.0] = 255
      cv2.imwrite(str(cam_dir / "rgb" / f"{f:04d}.png"), rgb[..., ::-1])
      depth = (500 + 120 * np.sin(xx / 9.0) * np.cos(yy / 7.0)).astype(np.uint16)
      depth[::7, ::5] = 0
      cv2.imwrite(str(cam_dir / "depth" / f"{f:04d}.png"), depth)
  T.build_tables(root, "kinect", [0, 1], config=T.TableConfig(friction_threshold=0.6), progress=False)
  return root


def config_for(root, **kw):
  base = P.PipelineConfig(dataset=str(root), camera="kinect", split="train", batch_size=4,
                          image_wh=NET_WH, crop_scale=(0.6, 1.0), colour_jitter=0.2, seed=3,
                          read_threads=1, num_workers=0)
  return dataclasses.replace(base, **kw)


def take(it, n):
  return [next(it) for _ in range(n)]


def test_batch_contract_labels_exact_and_marker_lands_at_K(mini_dataset):
  it = P.make_train_iterator(config_for(mini_dataset, colour_jitter=0.0), LABELS, mesh=None)
  batch = next(it)
  w, h = NET_WH
  assert batch["rgb"].dtype == np.uint8 and batch["rgb"].shape == (4, h, w, 3)
  assert batch["depth"].dtype == np.float32 and batch["depth"].shape == (4, h, w)
  assert batch["K"].shape == (4, 3, 3) and batch["camera_pose"].shape == (4, 4, 4)
  m = batch["table_mask"].shape[1]
  assert m & (m - 1) == 0 and batch["table_point"].shape == (4, m, 3)
  assert batch["valid"].all()
  avh = np.asarray(jax.jit(lambda b: L.avh_from_batch(b, LABELS))(batch))
  for i in range(4):
    scene = int(batch["scene"][i])
    table = T.load_table(T.table_path(mini_dataset / "grasp_tables", scene, "kinect"))
    ref = loop_avh_table(table, batch["camera_pose"][i], batch["K"][i], (h, w), LABELS, batch["depth"][i])
    np.testing.assert_array_equal(avh[i], ref)
    # the dot drawn at MARK's source projection appears where the batch's K projects MARK
    inv = np.linalg.inv(batch["camera_pose"][i])
    u, v = np.asarray(geo.project(inv[:3, :3] @ MARK + inv[:3, 3], batch["K"][i]))
    bright = np.argwhere(batch["rgb"][i].min(-1) > 200)
    if 2 <= u < w - 2 and 2 <= v < h - 2:
      cy, cx = bright.mean(0)
      assert abs(cx - u) < 0.75 and abs(cy - v) < 0.75, (cx, cy, u, v)
  assert avh.sum() > 0
  # crops differ between records: the pipeline really augments
  assert len({tuple(np.round(k.ravel(), 3)) for k in batch["K"]}) > 1


def test_same_seed_same_batches_and_host_labels_equal_device_labels(mini_dataset):
  cfg = config_for(mini_dataset)
  a = take(P.make_train_iterator(cfg, LABELS, mesh=None), 3)
  b = take(P.make_train_iterator(cfg, LABELS, mesh=None), 3)
  for x, y in zip(a, b):
    assert x.keys() == y.keys()
    for k in x:
      np.testing.assert_array_equal(x[k], y[k])
  c = next(P.make_train_iterator(dataclasses.replace(cfg, seed=4), LABELS, mesh=None))
  assert not np.array_equal(c["rgb"], a[0]["rgb"])
  host = take(P.make_train_iterator(dataclasses.replace(cfg, labels="host"), LABELS, mesh=None), 2)
  for x, y in zip(a, host):
    assert "avh" in y and "table_mask" not in y
    np.testing.assert_array_equal(y["rgb"], x["rgb"])
    np.testing.assert_array_equal(np.asarray(L.avh_from_batch(y, LABELS)),
                                  np.asarray(L.avh_from_batch(x, LABELS)))


def test_store_labels_equal_device_labels(mini_dataset):
  cfg = config_for(mini_dataset)
  dev = next(P.make_train_iterator(cfg, LABELS, mesh=None))
  st_cfg = dataclasses.replace(cfg, labels="store")
  store_batch = next(P.make_train_iterator(st_cfg, LABELS, mesh=None))
  assert "table_mask" not in store_batch and store_batch["table_index"].dtype == np.int32
  store, slots = P.load_table_store(st_cfg)
  assert slots == {0: 0, 1: 1} and store.mask.shape[0] == 2
  np.testing.assert_array_equal(store_batch["table_index"], [slots[int(s)] for s in store_batch["scene"]])
  fn = jax.jit(lambda b, t: L.avh_from_batch(b, LABELS, tables=t))
  np.testing.assert_array_equal(np.asarray(fn(store_batch, store)),
                                np.asarray(L.avh_from_batch(dev, LABELS)))
  with pytest.raises(ValueError, match="table store"):
    L.avh_from_batch(store_batch, LABELS)
  # tiny tables: 'auto' ships no orientation sets; 'on' does, with the same labels
  assert "table_orientation" not in dev and not store.has_orientations
  on = dataclasses.replace(cfg, orientation_set="on")
  dev_on = next(P.make_train_iterator(on, LABELS, mesh=None))
  u = dev_on["table_orientation_approach"].shape[1]
  assert u == P.resolve_max_orientations(on, [0, 1], dev_on["table_mask"].shape[1]) > 0
  assert dev_on["table_orientation"].shape == dev_on["table_mask"].shape
  store_on, _ = P.load_table_store(dataclasses.replace(on, labels="store"))
  assert store_on.num_orientations == u
  np.testing.assert_array_equal(np.asarray(fn(store_batch, store_on)),
                                np.asarray(L.avh_from_batch(dev, LABELS)))
  np.testing.assert_array_equal(np.asarray(L.avh_from_batch(dev_on, LABELS)),
                                np.asarray(L.avh_from_batch(dev, LABELS)))
  with pytest.raises(ValueError, match="orientation_set"):
    P.resolve_max_orientations(dataclasses.replace(cfg, orientation_set="yes"), [0], 8)


def test_compact_store_gives_the_full_tables_avh_and_the_size_it_says(mini_dataset, caplog):
  """With orientation sets the store keeps only what the rasteriser reads (19 B per row): the
  AVH of a batch is the full tables' bit for bit, and its bytes are table_store_bytes'."""
  cfg = config_for(mini_dataset, labels="store", orientation_set="on")
  batch = next(P.make_train_iterator(cfg, LABELS, mesh=None))
  with caplog.at_level(logging.INFO, logger=P.__name__):
    store, slots = P.load_table_store(cfg)
  logged = [r.getMessage() for r in caplog.records if r.name == P.__name__]
  assert len(logged) == 1 and "compact layout, 19 B per row" in logged[0], logged
  assert store.is_rasteriser_table and store.has_orientations and store.approach is None
  assert store.orientation.dtype == np.uint16
  m, u = store.size, store.num_orientations
  root = mini_dataset / "grasp_tables"
  loaded = [T.load_table(T.table_path(root, s, "kinect"), m, num_orientations=u)
            for s in sorted(slots)]
  full = L.GraspTable(**{n: np.stack([getattr(t, n) for t in loaded])
                         for n in loaded[0].present_field_names()})
  assert not full.is_rasteriser_table
  graded = dataclasses.replace(LABELS, value="friction")
  fn = jax.jit(lambda b, t, c: L.avh_from_batch(b, c, tables=t), static_argnums=2)
  for config in (LABELS, graded):
    ours = np.asarray(fn(batch, store, config))
    assert ours.sum() > 0
    np.testing.assert_array_equal(ours, np.asarray(fn(batch, jax.device_put(full), config)))
  size = P.table_store_bytes(cfg)
  nbytes = sum(a.nbytes for a in jax.tree.leaves(store))
  assert size["layout"] == "compact" and size["store_bytes_per_device"] == nbytes
  assert size["bytes_per_device"]["compact"] == nbytes == 2 * (m * 19 + u * 24)
  assert size["bytes_per_device"]["full"] == sum(a.nbytes for a in jax.tree.leaves(full))
  assert size["bytes_per_row"] == {"compact": 19, "full": 57}
  assert (size["scenes"], size["max_grasps"], size["orientations"]) == (2, m, u)
  rows = sorted(int(t.mask.sum()) for t in loaded)
  assert size["rows_per_scene"] == {"min": rows[0], "median": np.median(rows), "max": rows[1]}
  # tiny tables under 'auto' ship no sets: the store is the full tables, as before
  auto = dataclasses.replace(cfg, orientation_set="auto")
  plain, _ = P.load_table_store(auto)
  size = P.table_store_bytes(auto)
  assert not plain.has_orientations and not plain.is_rasteriser_table
  assert size["layout"] == "full" and size["orientations"] == 0
  assert size["bytes_per_row"]["full"] == 53
  assert size["store_bytes_per_device"] == sum(a.nbytes for a in jax.tree.leaves(plain))
  assert size["compact_orientations"] == u
  assert size["bytes_per_device"]["compact"] == 2 * (m * 19 + u * 24)


def test_iterator_state_resumes_exactly(mini_dataset):
  cfg = config_for(mini_dataset)
  it = P.make_train_iterator(cfg, LABELS, mesh=None)
  next(it)
  state = it.get_state()
  expected = take(it, 3)  # crosses the epoch boundary (8 frames, batch 4)
  fresh = P.make_train_iterator(cfg, LABELS, mesh=None)
  fresh.set_state(state)
  for x, y in zip(expected, take(fresh, 3)):
    np.testing.assert_array_equal(x["rgb"], y["rgb"])
    np.testing.assert_array_equal(x["scene"] * 10 + x["frame"], y["scene"] * 10 + y["frame"])


def test_eval_iterator_shards_per_process_and_pads(mini_dataset):
  cfg = config_for(mini_dataset, batch_size=6)
  seen = []
  for pi in range(2):
    batches = list(P.make_eval_iterator(cfg, "train", LABELS, mesh=None, process_index=pi, process_count=2))
    assert all(b["rgb"].shape[0] == 3 for b in batches)
    seen += [(int(s), int(f), bool(v)) for b in batches for s, f, v in zip(b["scene"], b["frame"], b["valid"])]
  valid = sorted((s, f) for s, f, v in seen if v)
  assert valid == sorted((s, f) for s in (0, 1) for f in FRAMES)  # every frame once
  assert len(seen) == 12 and sum(not v for *_, v in seen) == 4
  with pytest.raises(ValueError, match="divisible"):
    P.make_eval_iterator(dataclasses.replace(cfg, batch_size=5), "train", LABELS, mesh=None, process_count=2)


def test_processes_build_their_rows_of_the_one_process_batches(mini_dataset):
  """Two processes' train batches, stacked in process order, are the one-process batches:
  the same frames, the same augmentation draws, across the epoch boundary."""
  cfg = config_for(mini_dataset)
  one = take(P.make_train_iterator(cfg, LABELS, mesh=None), 3)
  parts = [take(P.make_train_iterator(cfg, LABELS, mesh=None, process_index=pi, process_count=2), 3)
           for pi in range(2)]
  for whole, first, second in zip(one, *parts):
    assert first["rgb"].shape[0] == second["rgb"].shape[0] == whole["rgb"].shape[0] // 2
    for key in ("scene", "frame", "rgb", "K", "depth"):
      np.testing.assert_array_equal(np.concatenate([first[key], second[key]]), whole[key], err_msg=key)


def test_batches_are_placed_on_the_mesh(mini_dataset):
  mesh = P.make_mesh()
  assert mesh.devices.size == 8
  batch = next(P.make_train_iterator(config_for(mini_dataset, batch_size=8), LABELS, mesh=mesh))
  assert isinstance(batch["rgb"], jax.Array) and batch["rgb"].shape[0] == 8
  assert batch["table_point"].sharding.spec == jax.sharding.PartitionSpec("data")
  assert len(batch["rgb"].addressable_shards) == 8
  avh = jax.jit(lambda b: L.avh_from_batch(b, LABELS))(batch)
  assert avh.shape == (8, 12, 16, 360)
  assert avh.sharding.spec[0] == "data"  # the AVH stays split like the batch
  host = next(P.make_train_iterator(config_for(mini_dataset, batch_size=8), LABELS, mesh=None))
  np.testing.assert_array_equal(np.asarray(avh), np.asarray(L.avh_from_batch(host, LABELS)))


def test_crop_box_and_missing_tables(tmp_path, mini_dataset):
  rng = np.random.default_rng(0)
  for _ in range(50):
    x0, y0, w, h = P.crop_box(rng, SRC_WH, (384, 288), (0.5, 1.0))
    assert 0 <= x0 and x0 + w <= SRC_WH[0] and 0 <= y0 and y0 + h <= SRC_WH[1]
    assert abs(w / h - 4 / 3) < 0.05
  assert P.crop_box(None, (1280, 720), (384, 288), (1.0, 1.0)) == (160, 0, 960, 720)
  cfg = config_for(mini_dataset, tables=str(tmp_path / "none"))
  with pytest.raises(FileNotFoundError, match="labels build"):
    P.make_train_iterator(cfg, LABELS, mesh=None)


def test_label_thresholds_the_tables_cannot_give_are_refused(mini_dataset):
  """Labels looser than the tables' own mu threshold (built at 0.6 here) would silently be
  the tables' labels; a threshold below every coefficient (the release's 0.1 on labels with
  0.2, 0.4, ... 1.2) would train on all-zero targets. Both are errors naming the fix."""
  cfg = config_for(mini_dataset)
  with pytest.raises(ValueError, match=r"mu <= 0.6, but LabelConfig.friction_threshold is 0.8.*labels build"):
    P.make_train_iterator(cfg, dataclasses.replace(LABELS, friction_threshold=0.8), mesh=None)
  with pytest.raises(ValueError, match=r"0.1 keeps no grasp of the 2 grasp table.*smallest mu they hold is 0.2"):
    P.make_train_iterator(cfg, dataclasses.replace(LABELS, friction_threshold=0.1), mesh=None)
  stats = P._table_stats(cfg, [0, 1])
  P.check_label_friction(cfg, dataclasses.replace(LABELS, friction_threshold=0.1), stats, train=False)
  P.check_label_friction(cfg, LABELS, stats, train=True)   # the tables' own threshold is fine


@pytest.mark.slow
def test_worker_processes_are_deterministic(mini_dataset):
  """With a fixed worker count the batches repeat exactly (grain slices the records over
  workers, so a different worker count gives a different, equally seeded, order)."""
  cfg = config_for(mini_dataset, num_workers=2)
  a = take(P.make_train_iterator(cfg, LABELS, mesh=None), 2)
  b = take(P.make_train_iterator(cfg, LABELS, mesh=None), 2)
  for x, y in zip(a, b):
    np.testing.assert_array_equal(x["rgb"], y["rgb"])
    np.testing.assert_array_equal(x["table_point"], y["table_point"])
  frames = {(int(s), int(f)) for x in a for s, f in zip(x["scene"], x["frame"])}
  assert len(frames) == 8  # one epoch: every frame once


def test_a_dataset_without_validation_scenes_says_what_to_do(mini_dataset):
  """Trainers evaluate on ``val`` by default; a dataset made before it had none is told how to
  add them or how to evaluate elsewhere."""
  cfg = P.PipelineConfig(dataset=str(mini_dataset), camera="kinect")
  with pytest.raises(ValueError, match=r"split 'val' \(kinect\) has no frames; rerun `graspjax make-dataset`"):
    P._scenes_and_frames(cfg, "val")
  assert P._scenes_and_frames(cfg, "train")[0] == [0, 1]
