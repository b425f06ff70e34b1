"""Angle-View Net: shapes, stages, modalities, pixel shuffle, normals, weight loading."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspjax import geometry
from graspjax.avn import network as avn

TINY = avn.AVNConfig(
  encoder="tiny", width=8, decoder_widths=(16, 8), num_views=3, num_angles=2, dtype="float32"
)
HW = (64, 96)

# jitted once per (config, shape): eager flax compiles every op separately
init = jax.jit(avn.init, static_argnums=(1, 2))
apply = jax.jit(avn.apply, static_argnums=(2, 3))


def _batch(b=2, hw=HW, seed=0):
  rng = np.random.default_rng(seed)
  h, w = hw
  depth = rng.uniform(0.4, 1.0, (b, h, w)).astype(np.float32)
  depth[:, :3, :5] = 0.0
  K = np.stack([geometry.intrinsics_matrix(80.0, 80.0, w / 2, h / 2)] * b)
  return {
    "rgb": jnp.asarray(rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8)),
    "depth": jnp.asarray(depth),
    "K": jnp.asarray(K),
  }


@pytest.mark.parametrize("modality", ["rgbd", "rgb+normals"])  # covers every stream kind
def test_shapes_stages_and_modalities(modality):
  cfg = dataclasses.replace(TINY, modality=modality)
  variables = init(jax.random.key(0), cfg, HW)
  batch = _batch()
  logits, aux = apply(variables, batch, cfg, True)
  assert logits.shape == (2, 16, 24, 6) and logits.dtype == jnp.float32
  assert avn.grid_shape(HW) == (16, 24)
  assert set(aux["stages"]) == set(avn.STREAMS[modality]) | {"decoder"}
  for stream in avn.STREAMS[modality]:
    s = aux["stages"][stream]
    assert s["stage1"].shape == (2, 16, 24, 8) and s["stage4"].shape == (2, 2, 3, 64)
  # train-mode BN moves the statistics; eval mode returns the given ones untouched
  moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), aux["batch_stats"], variables["batch_stats"])
  assert max(jax.tree.leaves(moved)) > 0
  _, aux_eval = apply(variables, batch, cfg, False)
  assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), aux_eval["batch_stats"], variables["batch_stats"]))
  # every input stream reaches the output
  other = dict(batch, rgb=jnp.asarray(255 - np.asarray(batch["rgb"])), depth=batch["depth"][:, ::-1] * 1.0)
  l2, _ = apply(variables, other, cfg, False)
  l1, _ = apply(variables, batch, cfg, False)
  assert float(jnp.max(jnp.abs(l1 - l2))) > 0


def test_resnet_sizes_and_paper_output_stride():
  for enc, n_params in [("resnet18", 11_176_512), ("resnet34", 21_284_672), ("resnet50", 23_508_032)]:
    cfg = avn.AVNConfig(encoder=enc, decoder_widths=(1024, 512) if enc == "resnet50" else (512, 256))
    shapes = jax.eval_shape(lambda r: avn.init(r, cfg, (288, 384)), jax.random.key(0))
    enc_params = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(shapes["params"]["encoder_rgb"]))
    # torchvision's resnet parameter counts without the fc layer
    assert enc_params == n_params, enc
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(shapes))
  out = jax.eval_shape(
    lambda v, x: avn.apply(v, x, cfg, False)[0], shapes, jax.ShapeDtypeStruct((1, 288, 384, 3), jnp.uint8)
  )
  assert out.shape == (1, 72, 96, 360)


def test_bfloat16_compute_float32_params():
  cfg = dataclasses.replace(TINY, dtype="bfloat16")
  hw = (32, 64)  # small: bf16 convolutions are slow on a CPU
  variables = init(jax.random.key(1), cfg, hw)
  assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(variables))
  logits, aux = apply(variables, _batch(hw=hw), cfg, False)
  assert logits.dtype == jnp.float32 and aux["stages"]["rgb"]["stage2"].dtype == jnp.bfloat16
  ref, _ = apply(variables, _batch(hw=hw), TINY, False)
  scale = float(jnp.max(jnp.abs(ref)))
  assert float(jnp.max(jnp.abs(logits - ref))) < 0.1 * scale


def test_bad_input_size_and_missing_field():
  variables = init(jax.random.key(0), TINY, HW)
  with pytest.raises(ValueError, match="multiples of 32"):
    avn.apply(variables, _batch(hw=(60, 96)), TINY, False)
  with pytest.raises(KeyError, match="'depth'"):
    avn.apply(variables, {"rgb": _batch()["rgb"]}, dataclasses.replace(TINY, modality="rgbd"), False)


def test_pixel_shuffle_matches_loop():
  x = np.random.default_rng(0).normal(size=(2, 3, 4, 12)).astype(np.float32)
  r = 2
  want = np.zeros((2, 6, 8, 3), np.float32)
  for b in range(2):
    for h in range(3):
      for w in range(4):
        for c in range(3):
          for i in range(r):
            for j in range(r):
              want[b, h * r + i, w * r + j, c] = x[b, h, w, c * r * r + i * r + j]
  np.testing.assert_array_equal(avn.pixel_shuffle(jnp.asarray(x), 2), want)


def test_normals_of_a_plane():
  h, w = 32, 40
  K = geometry.intrinsics_matrix(50.0, 55.0, 19.5, 15.5)
  n_true = np.array([0.3, -0.2, -1.0])
  n_true /= np.linalg.norm(n_true)
  # plane n . p = -0.8 (in front of the camera): depth along each pixel ray
  v, u = np.mgrid[0:h, 0:w].astype(np.float64)
  rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
  depth = (-0.8 / (rays @ n_true)).astype(np.float32)
  depth[10, 10] = 0.0
  n = np.asarray(avn.depth_normals(jnp.asarray(depth), jnp.asarray(K)))
  inner = np.ones((h, w), bool)
  inner[[0, -1], :] = inner[:, [0, -1]] = False
  inner[9:12, 9:12] = False
  np.testing.assert_allclose(n[inner], np.broadcast_to(n_true, n[inner].shape), atol=1e-4)
  assert np.all(n[10, 10] == 0) and np.all(n[0] == 0) and np.all(n[:, -1] == 0)


def _fake_state_dict(variables, cfg, seed=0):
  """A torchvision-layout state dict (torch shapes) with random values."""
  rng = np.random.default_rng(seed)
  out = {}
  for tkey, (coll, path) in avn.torchvision_key_map(cfg).items():
    leaf = variables[coll]
    for p in path:
      leaf = leaf[p]
    shape = leaf.shape
    if len(shape) == 4:
      shape = (shape[3], shape[2], shape[0], shape[1])
    val = rng.normal(size=shape).astype(np.float32)
    if tkey.endswith("running_var"):
      val = np.abs(val) + 0.5
    out[tkey] = val
  out["fc.weight"] = np.zeros((10, 64), np.float32)
  return out


def test_load_torchvision_layout(tmp_path):
  cfg = dataclasses.replace(TINY, modality="rgb+normals")
  variables = init(jax.random.key(0), cfg, HW)
  sd = _fake_state_dict(variables, cfg)
  path = tmp_path / "w.npz"
  np.savez(path, **sd)
  new = avn.load_torchvision_resnet(path, variables, cfg)
  for stream in ("rgb", "normals"):
    enc = new["params"][f"encoder_{stream}"]
    np.testing.assert_array_equal(enc["conv1"]["kernel"], sd["conv1.weight"].transpose(2, 3, 1, 0))
    np.testing.assert_array_equal(enc["layer2_0"]["downsample_bn"]["scale"], sd["layer2.0.downsample.1.weight"])
    np.testing.assert_array_equal(
      new["batch_stats"][f"encoder_{stream}"]["layer3_0"]["bn2"]["var"], sd["layer3.0.bn2.running_var"]
    )
  np.testing.assert_array_equal(new["params"]["head"]["kernel"], variables["params"]["head"]["kernel"])
  # safetensors works too
  from safetensors.numpy import save_file

  save_file(sd, str(tmp_path / "w.safetensors"))
  again = avn.load_torchvision_resnet(tmp_path / "w.safetensors", variables, cfg)
  assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), again, new))

  bad = dict(sd)
  del bad["layer4.0.conv2.weight"]
  np.savez(tmp_path / "missing.npz", **bad)
  with pytest.raises(KeyError, match=r"missing\.npz.*layer4\.0\.conv2\.weight"):
    avn.load_torchvision_resnet(tmp_path / "missing.npz", variables, cfg)
  bad = dict(sd, **{"layer1.0.bn1.weight": np.zeros(7, np.float32)})
  np.savez(tmp_path / "shape.npz", **bad)
  with pytest.raises(ValueError, match=r"shape\.npz.*layer1\.0\.bn1\.weight.*\(7,\)"):
    avn.load_torchvision_resnet(tmp_path / "shape.npz", variables, cfg)
  with pytest.raises(FileNotFoundError):
    avn.load_torchvision_resnet(tmp_path / "nope.npz", variables, cfg)


@pytest.mark.torch
def test_resnet50_matches_torchvision(tmp_path):
  torch = pytest.importorskip("torch", reason="torch is not installed")
  torchvision = pytest.importorskip("torchvision", reason="torchvision is not installed")
  torch.manual_seed(0)
  net = torchvision.models.resnet50(weights=None).eval()
  with torch.no_grad():  # non-trivial BN statistics, so eval-mode BN is really tested
    for m in net.modules():
      if isinstance(m, torch.nn.BatchNorm2d):
        m.running_mean.uniform_(-0.2, 0.2)
        m.running_var.uniform_(0.5, 1.5)
        m.weight.uniform_(0.5, 1.5)
        m.bias.uniform_(-0.2, 0.2)
  np.savez(tmp_path / "r50.npz", **{k: v.numpy() for k, v in net.state_dict().items()})
  cfg = avn.AVNConfig(encoder="resnet50", dtype="float32", num_views=2, num_angles=2)
  hw = (64, 96)
  variables = avn.load_torchvision_resnet(tmp_path / "r50.npz", avn.init(jax.random.key(0), cfg, hw), cfg)
  x = np.random.default_rng(0).normal(size=(2, hw[0], hw[1], 3)).astype(np.float32)
  _, aux = avn.apply_streams(variables, {"rgb": jnp.asarray(x)}, cfg, train=False)
  with torch.no_grad():
    t = torch.from_numpy(x.transpose(0, 3, 1, 2))
    t = net.maxpool(net.relu(net.bn1(net.conv1(t))))
    want = {"stem": t}
    for i in range(1, 5):
      t = getattr(net, f"layer{i}")(t)
      want[f"stage{i}"] = t
  for name, ref in want.items():
    got = np.asarray(aux["stages"]["rgb"][name])
    ref = ref.numpy().transpose(0, 2, 3, 1)
    np.testing.assert_allclose(got, ref, rtol=1e-3, atol=1e-3 * np.abs(ref).max(), err_msg=name)
