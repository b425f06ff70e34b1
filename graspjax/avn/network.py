"""The Angle-View Net (AVN): ResNet encoder + DUC decoder -> Angle-View Heatmap logits.

Flax (linen) modules inside, a pure functional surface outside:

* :class:`AVNConfig` -- every architecture knob (encoder depth, SE blocks, decoder
  widths, V, A, compute dtype, input modality, input normalisation).
* :func:`init` ``(rng, config, image_hw) -> variables`` (``{'params', 'batch_stats'}``,
  float32 parameters whatever the compute dtype).
* :func:`apply` ``(variables, inputs, config, train) -> (logits, aux)``: logits float32
  ``(B, G_H, G_W, V*A)`` at output stride 4 (288x384 in -> 72x96 out); ``aux`` holds
  ``'batch_stats'`` (the updated statistics when ``train``, the given ones otherwise) and
  ``'stages'`` (every encoder stage of every input stream, plus the decoder output), so
  probes and ablations can reach any feature (big_vision style).
* :func:`model_inputs` ``(batch, config) -> {stream: (B, H, W, C) float32}``: the network
  input of each stream computed from one batch (uint8 RGB, metric depth, intrinsics), so
  modality ablations (rgb | depth | rgbd | normals | rgb+normals) run from the same data.
  :func:`depth_normals` computes surface normals from the point map of a depth image.
* :func:`load_torchvision_resnet` ``(path, variables, config) -> variables``: ImageNet
  initialisation from a local file holding a torchvision-layout ResNet ``state_dict``
  (``.safetensors`` or ``.npz``).

Architecture (paper, Sec. III-B): ResNet v1.5 encoder (stride in the 3x3 conv of the
bottleneck, as torchvision), output stride 32; pixel shuffle x2; two DUC blocks (conv3x3
-> BN -> ReLU -> pixel shuffle x2); a final conv to ``V*A`` channels. Class index
``c = view * A + angle`` (graspjax.geometry). For ``rgb+normals`` each stream has its own
encoder and the stage-4 features are concatenated before the decoder (late fusion).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Literal, Mapping

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from safetensors.numpy import load_file

from graspjax import geometry

Encoder = Literal["tiny", "resnet18", "resnet34", "resnet50"]
Modality = Literal["rgb", "depth", "rgbd", "normals", "rgb+normals"]

# (block kind, blocks per stage) of each encoder; 'tiny' is a one-block-per-stage
# BasicBlock ResNet for tests (flax examples/imagenet's _ResNet1 idea).
ENCODERS: dict[str, tuple[str, tuple[int, int, int, int]]] = {
  "tiny": ("basic", (1, 1, 1, 1)),
  "resnet18": ("basic", (2, 2, 2, 2)),
  "resnet34": ("basic", (3, 4, 6, 3)),
  "resnet50": ("bottleneck", (3, 4, 6, 3)),
}

# The streams (separate encoders) of each modality and their input channels.
STREAMS: dict[str, tuple[str, ...]] = {
  "rgb": ("rgb",),
  "depth": ("depth",),
  "rgbd": ("rgbd",),
  "normals": ("normals",),
  "rgb+normals": ("rgb", "normals"),
}
STREAM_CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4, "normals": 3}

OUTPUT_STRIDE = 4
ENCODER_STRIDE = 32

# torchvision's ResNet init: kaiming_normal_(mode='fan_out', nonlinearity='relu') for
# convs. Plain (not truncated) normals, which are also far cheaper to compile on CPU.
CONV_INIT = nn.initializers.variance_scaling(2.0, "fan_out", "normal")
DENSE_INIT = nn.initializers.variance_scaling(1.0, "fan_in", "normal")


@dataclasses.dataclass(frozen=True)
class AVNConfig:
  """Architecture of the Angle-View Net.

  Attributes:
    encoder: ResNet depth ('tiny' is a one-block-per-stage test variant).
    width: channels of the stem (64 in torchvision; stage i has ``width * 2**i``
      channels, times 4 for bottleneck blocks). Pretrained weights need 64.
    se: squeeze-excitation in every residual block (SE-ResNet); ``se_ratio`` is the
      channel reduction of its bottleneck.
    decoder_widths: output channels of the conv3x3 of the two DUC blocks (each is
      followed by a pixel shuffle x2, which divides the channels by 4). The paper's
      released model uses (1024, 512) after a ResNet-50.
    head_kernel: kernel size of the final conv to ``V*A`` channels.
    num_views, num_angles: V and A (paper: 60, 6).
    dtype: compute dtype of convs/BN ('bfloat16' on accelerators); parameters and
      logits are always float32.
    modality: network input, computed from the batch by :func:`model_inputs`.
    rgb_mean, rgb_std: RGB normalisation in [0, 1] units (ImageNet by default, what
      torchvision weights expect).
    depth_mean, depth_std: depth normalisation in metres; invalid (0) depth becomes 0
      after normalisation.
    bn_momentum, bn_epsilon: BatchNorm (torchvision: momentum 0.1 == flax 0.9, eps 1e-5).
  """

  encoder: Encoder = "resnet50"
  width: int = 64
  se: bool = False
  se_ratio: int = 16
  decoder_widths: tuple[int, int] = (1024, 512)
  head_kernel: int = 3
  num_views: int = 60
  num_angles: int = 6
  dtype: Literal["bfloat16", "float32"] = "bfloat16"
  modality: Modality = "rgb"
  rgb_mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
  rgb_std: tuple[float, float, float] = (0.229, 0.224, 0.225)
  depth_mean: float = 0.6
  depth_std: float = 0.3
  bn_momentum: float = 0.9
  bn_epsilon: float = 1e-5

  def __post_init__(self):
    if self.encoder not in ENCODERS:
      raise ValueError(f"AVNConfig.encoder: expected one of {list(ENCODERS)}, got {self.encoder!r}")
    if self.modality not in STREAMS:
      raise ValueError(f"AVNConfig.modality: expected one of {list(STREAMS)}, got {self.modality!r}")
    if len(self.decoder_widths) != 2 or any(w % 4 for w in self.decoder_widths):
      raise ValueError(
        f"AVNConfig.decoder_widths: expected two widths divisible by 4 (pixel shuffle x2), "
        f"got {self.decoder_widths}"
      )

  @property
  def num_classes(self) -> int:
    """V*A, the AVH channel count."""
    return self.num_views * self.num_angles

  @property
  def compute_dtype(self):
    return jnp.bfloat16 if self.dtype == "bfloat16" else jnp.float32


def grid_shape(image_hw) -> tuple[int, int]:
  """AVH grid ``(G_H, G_W)`` of an ``(H, W)`` input: ``(H/4, W/4)``; H, W multiples of 32."""
  h, w = image_hw
  if h % ENCODER_STRIDE or w % ENCODER_STRIDE:
    raise ValueError(f"AVN input size {h}x{w}: height and width must be multiples of 32")
  return h // OUTPUT_STRIDE, w // OUTPUT_STRIDE


# --------------------------------------------------------------------------- inputs


def depth_normals(depth: jnp.ndarray, K: jnp.ndarray) -> jnp.ndarray:
  """Unit surface normals ``(H, W, 3)`` of a depth image, facing the camera.

  The normal at a pixel is the cross product of the central differences of the point
  map (:func:`graspjax.geometry.depth_to_points`) along columns and rows, oriented so
  that ``n . p < 0`` (towards the camera). Pixels whose own depth or any of the four
  neighbours used is invalid (``<= 0``), and image borders, get a zero normal.

  Args:
    depth: ``(H, W)`` float metres, 0 = invalid.
    K: ``(3, 3)`` intrinsics of that image.

  Returns: float32 ``(H, W, 3)``.
  """
  depth = depth.astype(jnp.float32)
  points = geometry.depth_to_points(depth, K)
  valid = depth > 0
  pad_p = jnp.pad(points, ((1, 1), (1, 1), (0, 0)))
  pad_v = jnp.pad(valid, ((1, 1), (1, 1)))
  du = pad_p[1:-1, 2:] - pad_p[1:-1, :-2]
  dv = pad_p[2:, 1:-1] - pad_p[:-2, 1:-1]
  ok = valid & pad_v[1:-1, 2:] & pad_v[1:-1, :-2] & pad_v[2:, 1:-1] & pad_v[:-2, 1:-1]
  n = jnp.cross(du, dv)
  norm = jnp.linalg.norm(n, axis=-1, keepdims=True)
  ok = ok & (norm[..., 0] > 0)
  n = n / jnp.where(norm > 0, norm, 1.0)
  flip = jnp.sum(n * points, axis=-1, keepdims=True) > 0
  n = jnp.where(flip, -n, n)
  return jnp.where(ok[..., None], n, 0.0)


def _normalised_rgb(rgb, config: AVNConfig):
  x = rgb.astype(jnp.float32)
  if jnp.issubdtype(rgb.dtype, jnp.integer):
    x = x / 255.0
  mean = jnp.asarray(config.rgb_mean, jnp.float32)
  std = jnp.asarray(config.rgb_std, jnp.float32)
  return (x - mean) / std


def _normalised_depth(depth, config: AVNConfig):
  d = depth.astype(jnp.float32)
  return jnp.where(d > 0, (d - config.depth_mean) / config.depth_std, 0.0)[..., None]


def model_inputs(inputs, config: AVNConfig) -> dict[str, jnp.ndarray]:
  """Network input of every stream of ``config.modality``, from one batch.

  Args:
    inputs: a mapping with the fields the modality needs -- ``'rgb'`` uint8 (or float
      in [0, 1]) ``(B, H, W, 3)``; ``'depth'`` float metres ``(B, H, W)`` (0 invalid);
      ``'K'`` float ``(B, 3, 3)`` (normals only) -- or a bare ``(B, H, W, 3)`` RGB array.
    config: the model config.

  Returns: ``{stream: float32 (B, H, W, C)}`` with the streams of
  ``STREAMS[config.modality]``.
  """
  if not isinstance(inputs, Mapping):
    inputs = {"rgb": inputs}

  def need(name):
    if name not in inputs:
      raise KeyError(
        f"AVN modality {config.modality!r} needs batch field {name!r}; got {sorted(inputs)}"
      )
    return inputs[name]

  out = {}
  for stream in STREAMS[config.modality]:
    if stream == "rgb":
      out[stream] = _normalised_rgb(need("rgb"), config)
    elif stream == "depth":
      out[stream] = _normalised_depth(need("depth"), config)
    elif stream == "rgbd":
      out[stream] = jnp.concatenate(
        [_normalised_rgb(need("rgb"), config), _normalised_depth(need("depth"), config)], -1
      )
    elif stream == "normals":
      out[stream] = jax.vmap(depth_normals)(need("depth"), need("K").astype(jnp.float32))
  return out


# -------------------------------------------------------------------------- modules


def pixel_shuffle(x: jnp.ndarray, r: int = 2) -> jnp.ndarray:
  """Depth-to-space ``(B, H, W, C*r*r) -> (B, H*r, W*r, C)`` in torch's PixelShuffle order.

  Input channel ``c*r*r + i*r + j`` goes to output channel ``c`` at ``(h*r + i, w*r + j)``.
  """
  b, h, w, c = x.shape
  if c % (r * r):
    raise ValueError(f"pixel_shuffle: {c} channels not divisible by {r * r}")
  x = x.reshape(b, h, w, c // (r * r), r, r)
  x = x.transpose(0, 1, 4, 2, 5, 3)
  return x.reshape(b, h * r, w * r, c // (r * r))


def _conv(features, kernel, stride, dtype, name):
  p = kernel // 2
  return nn.Conv(
    features, (kernel, kernel), (stride, stride), padding=((p, p), (p, p)), use_bias=False,
    dtype=dtype, param_dtype=jnp.float32, kernel_init=CONV_INIT, name=name,
  )


class SqueezeExcitation(nn.Module):
  """Channel attention (Hu et al. 2018): x * sigmoid(W2 relu(W1 mean_hw(x)))."""

  ratio: int
  dtype: Any

  @nn.compact
  def __call__(self, x):
    c = x.shape[-1]
    s = jnp.mean(x, axis=(1, 2), keepdims=True)
    s = nn.relu(nn.Dense(max(c // self.ratio, 1), dtype=self.dtype, param_dtype=jnp.float32, kernel_init=DENSE_INIT, name="reduce")(s))
    s = nn.sigmoid(nn.Dense(c, dtype=self.dtype, param_dtype=jnp.float32, kernel_init=DENSE_INIT, name="expand")(s))
    return x * s


class ResidualBlock(nn.Module):
  """torchvision BasicBlock / Bottleneck (v1.5: stride on the 3x3 conv)."""

  kind: str
  features: int
  stride: int
  config: AVNConfig

  @nn.compact
  def __call__(self, x, train: bool):
    cfg = self.config
    dt = cfg.compute_dtype

    def bn(name):
      return nn.BatchNorm(
        use_running_average=not train, momentum=cfg.bn_momentum, epsilon=cfg.bn_epsilon,
        dtype=dt, param_dtype=jnp.float32, name=name,
      )

    if self.kind == "basic":
      out_features = self.features
      y = nn.relu(bn("bn1")(_conv(self.features, 3, self.stride, dt, "conv1")(x)))
      y = bn("bn2")(_conv(self.features, 3, 1, dt, "conv2")(y))
    else:
      out_features = self.features * 4
      y = nn.relu(bn("bn1")(_conv(self.features, 1, 1, dt, "conv1")(x)))
      y = nn.relu(bn("bn2")(_conv(self.features, 3, self.stride, dt, "conv2")(y)))
      y = bn("bn3")(_conv(out_features, 1, 1, dt, "conv3")(y))
    if cfg.se:
      y = SqueezeExcitation(cfg.se_ratio, dt, name="se")(y)
    if self.stride != 1 or x.shape[-1] != out_features:
      x = bn("downsample_bn")(_conv(out_features, 1, self.stride, dt, "downsample_conv")(x))
    return nn.relu(x + y)


class ResNetEncoder(nn.Module):
  """ResNet v1.5 trunk (no pooling head). Returns ``{'stem', 'stage1'..'stage4'}``.

  Strides: stem 4 (conv 7x7/2 + max-pool 3x3/2), stage1 4, stage2 8, stage3 16,
  stage4 32. Submodule names mirror torchvision's (``conv1``, ``bn1``, ``layer{i}_{j}``)
  so :func:`load_torchvision_resnet` is a direct mapping.
  """

  config: AVNConfig

  @nn.compact
  def __call__(self, x, train: bool):
    cfg = self.config
    dt = cfg.compute_dtype
    kind, blocks = ENCODERS[cfg.encoder]
    x = x.astype(dt)
    x = _conv(cfg.width, 7, 2, dt, "conv1")(x)
    x = nn.BatchNorm(
      use_running_average=not train, momentum=cfg.bn_momentum, epsilon=cfg.bn_epsilon,
      dtype=dt, param_dtype=jnp.float32, name="bn1",
    )(x)
    x = nn.relu(x)
    x = nn.max_pool(x, (3, 3), (2, 2), padding=((1, 1), (1, 1)))
    stages = {"stem": x}
    for i, n in enumerate(blocks):
      for j in range(n):
        stride = 2 if (i > 0 and j == 0) else 1
        x = ResidualBlock(kind, cfg.width * 2**i, stride, cfg, name=f"layer{i + 1}_{j}")(x, train)
      stages[f"stage{i + 1}"] = x
    return stages


class AngleViewNet(nn.Module):
  """Encoder(s) + pixel shuffle + 2 DUC blocks + final conv. See the module docstring."""

  config: AVNConfig

  @nn.compact
  def __call__(self, streams: dict[str, jnp.ndarray], train: bool):
    cfg = self.config
    dt = cfg.compute_dtype
    stages = {}
    feats = []
    for name in STREAMS[cfg.modality]:
      s = ResNetEncoder(cfg, name=f"encoder_{name}")(streams[name], train)
      stages[name] = s
      feats.append(s["stage4"])
    x = feats[0] if len(feats) == 1 else jnp.concatenate(feats, axis=-1)
    x = pixel_shuffle(x, 2)
    for k, w in enumerate(cfg.decoder_widths):
      x = _conv(w, 3, 1, dt, f"duc{k + 1}_conv")(x)
      x = nn.BatchNorm(
        use_running_average=not train, momentum=cfg.bn_momentum, epsilon=cfg.bn_epsilon,
        dtype=dt, param_dtype=jnp.float32, name=f"duc{k + 1}_bn",
      )(x)
      x = pixel_shuffle(nn.relu(x), 2)
    stages["decoder"] = x
    p = cfg.head_kernel // 2
    logits = nn.Conv(
      cfg.num_classes, (cfg.head_kernel, cfg.head_kernel), padding=((p, p), (p, p)),
      dtype=dt, param_dtype=jnp.float32, kernel_init=DENSE_INIT, name="head",
    )(x)
    return logits.astype(jnp.float32), stages


# ------------------------------------------------------------------- pure surface


def _dummy_inputs(config: AVNConfig, image_hw, batch: int = 1):
  h, w = image_hw
  return {
    s: jnp.zeros((batch, h, w, STREAM_CHANNELS[s]), jnp.float32) for s in STREAMS[config.modality]
  }


def init(rng: jax.Array, config: AVNConfig, image_hw=(288, 384)) -> dict:
  """Fresh variables ``{'params', 'batch_stats'}`` (float32) for ``(H, W)`` inputs.

  Distributions as torchvision's ResNet: conv kernels ``N(0, 2 / fan_out)`` (kaiming,
  fan-out, ReLU); the head conv and SE dense layers ``N(0, 1 / fan_in)``; BN scale 1,
  biases 0, running mean 0 / var 1. All normals come from ONE ``jax.random.normal``
  draw sliced per leaf (flax's per-parameter key folding costs minutes of XLA compile
  time on a CPU). Pure and jit-able (training calls it under ``jax.eval_shape`` and
  ``jit``); the values depend only on ``rng`` and the architecture.
  """
  grid_shape(image_hw)
  model = AngleViewNet(config)
  shapes = jax.eval_shape(
    lambda: model.init(jax.random.key(0), _dummy_inputs(config, image_hw), train=False)
  )
  params_flat = jax.tree_util.tree_flatten_with_path(shapes["params"])
  kernels = [(p, x) for p, x in params_flat[0] if _leaf_name(p) == "kernel"]
  total = sum(math.prod(x.shape) for _, x in kernels)
  noise = jax.random.normal(rng, (total,), jnp.float32)
  values = {}
  offset = 0
  for p, x in kernels:
    n = math.prod(x.shape)
    names = [getattr(k, "key", str(k)) for k in p]
    if len(x.shape) == 4 and names[0] != "head":
      std = math.sqrt(2.0 / (x.shape[0] * x.shape[1] * x.shape[3]))
    else:
      std = math.sqrt(1.0 / math.prod(x.shape[:-1]))
    values[tuple(names)] = noise[offset:offset + n].reshape(x.shape) * std
    offset += n

  def fill(path, x):
    names = tuple(getattr(k, "key", str(k)) for k in path)
    leaf = names[-1]
    if names in values:
      return values[names]
    if leaf in ("scale", "var"):
      return jnp.ones(x.shape, jnp.float32)
    return jnp.zeros(x.shape, jnp.float32)

  params = jax.tree_util.tree_map_with_path(fill, shapes["params"])
  batch_stats = jax.tree_util.tree_map_with_path(fill, shapes["batch_stats"])
  return {"params": params, "batch_stats": batch_stats}


def _leaf_name(path) -> str:
  k = path[-1]
  return getattr(k, "key", str(k))


def apply(variables: Mapping, inputs, config: AVNConfig, train: bool):
  """Run the AVN on a batch.

  Args:
    variables: ``{'params', 'batch_stats'}`` from :func:`init` or a checkpoint.
    inputs: a batch mapping (``'rgb'`` uint8 ``(B, H, W, 3)``, plus ``'depth'`` /
      ``'K'`` for the depth modalities; see :func:`model_inputs`) or a bare RGB array.
    config: the model config.
    train: BatchNorm uses batch statistics (and updates them) when True.

  Returns:
    ``(logits, aux)``: logits float32 ``(B, H/4, W/4, V*A)`` (raw scores; see
    :func:`graspjax.avn.losses.avh_scores`), aux ``{'batch_stats': ..., 'stages': {stream:
    {'stem', 'stage1'..'stage4'}, 'decoder': ...}}`` (``batch_stats`` are the updated
    statistics when ``train``, the given ones otherwise).
  """
  return apply_streams(variables, model_inputs(inputs, config), config, train)


def apply_streams(variables: Mapping, streams: Mapping, config: AVNConfig, train: bool):
  """:func:`apply` on precomputed network inputs ``{stream: float (B, H, W, C)}``."""
  names = STREAMS[config.modality]
  if set(streams) != set(names):
    raise KeyError(f"AVN modality {config.modality!r} takes streams {names}, got {sorted(streams)}")
  for name in names:
    grid_shape(streams[name].shape[1:3])
    if streams[name].shape[-1] != STREAM_CHANNELS[name]:
      raise ValueError(
        f"AVN stream {name!r}: expected {STREAM_CHANNELS[name]} channels, got shape "
        f"{streams[name].shape}"
      )
  model = AngleViewNet(config)
  v = {"params": variables["params"], "batch_stats": variables["batch_stats"]}
  if train:
    (logits, stages), updates = model.apply(v, dict(streams), train=True, mutable=["batch_stats"])
    batch_stats = updates["batch_stats"]
  else:
    logits, stages = model.apply(v, dict(streams), train=False)
    batch_stats = variables["batch_stats"]
  return logits, {"batch_stats": batch_stats, "stages": stages}


# -------------------------------------------------------------- torchvision weights


def _read_state_dict(path: str | os.PathLike) -> dict[str, np.ndarray]:
  path = os.fspath(path)
  if not os.path.isfile(path):
    raise FileNotFoundError(f"torchvision ResNet weights: no file {path}")
  if path.endswith(".safetensors"):
    return dict(load_file(path))
  if path.endswith(".npz"):
    with np.load(path) as z:
      return {k: z[k] for k in z.files}
  raise ValueError(f"torchvision ResNet weights {path}: expected a .safetensors or .npz file")


def torchvision_key_map(config: AVNConfig, stream: str = "rgb") -> dict[str, tuple[str, tuple[str, ...]]]:
  """Map of torchvision ``state_dict`` keys to ``(collection, path)`` in our variables.

  Covers the encoder of one stream: conv weights -> ``params/.../kernel``; BN
  ``weight/bias`` -> ``params/.../scale|bias``; ``running_mean/var`` ->
  ``batch_stats/.../mean|var``. ``fc.*`` and ``num_batches_tracked`` are not used.
  """
  kind, blocks = ENCODERS[config.encoder]
  root = (f"encoder_{stream}",)
  out = {}

  def conv(tkey, path):
    out[f"{tkey}.weight"] = ("params", root + path + ("kernel",))

  def bn(tkey, path):
    out[f"{tkey}.weight"] = ("params", root + path + ("scale",))
    out[f"{tkey}.bias"] = ("params", root + path + ("bias",))
    out[f"{tkey}.running_mean"] = ("batch_stats", root + path + ("mean",))
    out[f"{tkey}.running_var"] = ("batch_stats", root + path + ("var",))

  conv("conv1", ("conv1",))
  bn("bn1", ("bn1",))
  n_convs = 2 if kind == "basic" else 3
  for i, n in enumerate(blocks):
    for j in range(n):
      t, f = f"layer{i + 1}.{j}", (f"layer{i + 1}_{j}",)
      for k in range(1, n_convs + 1):
        conv(f"{t}.conv{k}", f + (f"conv{k}",))
        bn(f"{t}.bn{k}", f + (f"bn{k}",))
      if j == 0 and (i > 0 or kind == "bottleneck"):
        conv(f"{t}.downsample.0", f + ("downsample_conv",))
        bn(f"{t}.downsample.1", f + ("downsample_bn",))
  return out


def _to_flax(tkey: str, value: np.ndarray, config: AVNConfig, in_channels: int) -> np.ndarray:
  value = np.asarray(value, np.float32)
  if value.ndim == 4:  # torch conv (out, in, kh, kw) -> flax (kh, kw, in, out)
    value = value.transpose(2, 3, 1, 0)
    if tkey == "conv1.weight" and in_channels != value.shape[2]:
      # First conv of a non-RGB stream: RGB filters for the RGB channels of 'rgbd',
      # and the channel mean for every extra (depth) channel, a common adaptation.
      mean = value.mean(axis=2, keepdims=True)
      if in_channels == 1:
        value = mean
      elif in_channels == 4 and value.shape[2] == 3:
        value = np.concatenate([value, mean], axis=2)
  return value


def load_torchvision_resnet(
  path: str | os.PathLike, variables: Mapping, config: AVNConfig, streams: tuple[str, ...] | None = None
) -> dict:
  """ImageNet initialisation: copy a torchvision ResNet ``state_dict`` into ``variables``.

  Args:
    path: local ``.safetensors`` or ``.npz`` file with torchvision's key names
      (``conv1.weight``, ``layer1.0.bn1.running_mean``, ...), e.g. written by
      ``safetensors.torch.save_file(torchvision.models.resnet50(weights=...).state_dict(), p)``.
    variables: ``{'params', 'batch_stats'}`` from :func:`init` (same encoder depth).
    config: the model config (``width`` must be 64 to match torchvision).
    streams: the encoders to initialise (default: every stream of the modality). A
      1- or 4-channel first conv (depth, rgbd) gets the RGB filters' mean for its
      depth channel.

  Returns: new variables; the decoder, head and SE parameters keep their values.

  Raises:
    KeyError: the file lacks a key the encoder needs (all missing keys are named).
    ValueError: a tensor's shape does not match (file, key, both shapes named).
  """
  state = _read_state_dict(path)
  params = jax.tree_util.tree_map(np.asarray, dict(variables["params"]))
  stats = jax.tree_util.tree_map(np.asarray, dict(variables["batch_stats"]))
  params = _unfreeze(params)
  stats = _unfreeze(stats)
  tree = {"params": params, "batch_stats": stats}
  for stream in streams or STREAMS[config.modality]:
    mapping = torchvision_key_map(config, stream)
    missing = sorted(k for k in mapping if k not in state)
    if missing:
      raise KeyError(
        f"{path}: missing {len(missing)} torchvision ResNet key(s) needed by encoder "
        f"{config.encoder!r}: {missing[:8]}{' ...' if len(missing) > 8 else ''}"
      )
    for tkey, (coll, fpath) in mapping.items():
      node = tree[coll]
      for p in fpath[:-1]:
        if p not in node:
          raise KeyError(f"variables have no {coll}/{'/'.join(fpath)} (for {tkey}); wrong config?")
        node = node[p]
      old = node[fpath[-1]]
      new = _to_flax(tkey, state[tkey], config, STREAM_CHANNELS[stream])
      if new.shape != old.shape:
        raise ValueError(
          f"{path}: key {tkey!r} has shape {tuple(state[tkey].shape)} (as flax "
          f"{new.shape}); {coll}/{'/'.join(fpath)} needs {tuple(old.shape)}"
        )
      node[fpath[-1]] = new.astype(old.dtype)
  return {
    "params": jax.tree_util.tree_map(jnp.asarray, tree["params"]),
    "batch_stats": jax.tree_util.tree_map(jnp.asarray, tree["batch_stats"]),
  }


def _unfreeze(tree):
  if isinstance(tree, Mapping):
    return {k: _unfreeze(v) for k, v in tree.items()}
  return tree


def class_rotations(config: AVNConfig) -> jnp.ndarray:
  """Anchor rotation of every AVH channel, ``(V*A, 3, 3)`` (see graspjax.geometry)."""
  return geometry.class_rotations(config.num_views, config.num_angles)
