"""Benchmark: the AVN train step in JAX vs the same step in PyTorch, side by side.

  .venv/bin/python experiments/benchmarks/train_torch.py [--presets tiny,paper]
      [--paper-batch 2] [--reps 5] [--out FILE]

For each preset ('tiny' = experiments/configs/train_tiny.py; 'paper' =
train_graspnet.py: ResNet-50, 384x288, 60 x 6 classes, L2; float32 on a CPU) one process
holds both frameworks and:

1. builds graspjax's train state, copies every parameter and BatchNorm statistic into
   the PyTorch twin (experiments/benchmarks/train.py's torchvision-named AVN), and feeds
   both the same batch (the random source's first batch: uint8 RGB, a 0/1 AVH target);
2. checks the step: the loss, the global gradient norm and every parameter's gradient
   (max |g_jax - g_torch| / max |g_torch| per tensor, the worst tensor reported), and
   every parameter after one optimiser step (same Adam, same learning rate, same
   clipping);
3. times the full step (input normalisation, forward, loss, backward, clipping, Adam;
   JAX: the jitted, donated ``train.make_train_step``) interleaved, JAX, torch, JAX,
   torch, ..., after 3 warm-up steps each, with both frameworks on the same number of
   threads (this machine's cores; XLA:CPU's default, ``torch.set_num_threads``).

Differences that remain by construction: BatchNorm's running variance is updated with
the biased batch variance in flax and the unbiased one in torch (no effect on the loss,
the gradients or the parameters of this step). torch is optional: without it the script
says so and exits 0 (``pip install torch torchvision``; never a project dependency).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "experiments" / "benchmarks"))


def torch_model(cfg):
  """The PyTorch twin of ``cfg.model`` (train.py's ``_torch_worker`` architecture)."""
  import train as train_bench

  m = cfg.model
  spec = {"encoder": m.encoder, "width": m.width, "decoder_widths": list(m.decoder_widths),
          "head_kernel": m.head_kernel, "classes": m.num_classes, "image_hw": list(cfg.image_hw)}
  return train_bench._torch_worker({"build_only": True, "config": spec, "threads": os.cpu_count() or 1})


def decoder_key_map(cfg) -> dict:
  """torch twin ``decoder.*`` keys -> ``(collection, path)`` in graspjax's variables."""
  out = {}
  idx = 1  # decoder = [PixelShuffle, (Conv, BN, ReLU, PixelShuffle) x n, head Conv]
  for k in range(len(cfg.model.decoder_widths)):
    out[f"decoder.{idx}.weight"] = ("params", (f"duc{k + 1}_conv", "kernel"))
    bn = f"decoder.{idx + 1}"
    out[f"{bn}.weight"] = ("params", (f"duc{k + 1}_bn", "scale"))
    out[f"{bn}.bias"] = ("params", (f"duc{k + 1}_bn", "bias"))
    out[f"{bn}.running_mean"] = ("batch_stats", (f"duc{k + 1}_bn", "mean"))
    out[f"{bn}.running_var"] = ("batch_stats", (f"duc{k + 1}_bn", "var"))
    idx += 4
  out[f"decoder.{idx}.weight"] = ("params", ("head", "kernel"))
  out[f"decoder.{idx}.bias"] = ("params", ("head", "bias"))
  return out


def key_map(cfg) -> dict:
  """Every torch twin state_dict key (except ``num_batches_tracked``) -> graspjax path."""
  from graspjax.avn import network as avn

  return {**avn.torchvision_key_map(cfg.model, "rgb"), **decoder_key_map(cfg)}


def _get(tree, path):
  for p in path:
    tree = tree[p]
  return tree


def to_torch_layout(value: np.ndarray) -> np.ndarray:
  """flax conv ``(kh, kw, in, out)`` -> torch ``(out, in, kh, kw)``; vectors unchanged."""
  return value.transpose(3, 2, 0, 1) if value.ndim == 4 else value


def copy_into_torch(net, variables: dict, cfg) -> None:
  """Load graspjax's ``{'params', 'batch_stats'}`` into the torch twin, checking that
  every twin tensor is covered and the shapes match."""
  import torch

  kmap = key_map(cfg)
  sd = net.state_dict()
  missing = [k for k in sd if "num_batches" not in k and k not in kmap]
  if missing:
    raise KeyError(f"copy_into_torch: twin keys without a graspjax path: {missing[:5]}")
  new = {}
  for k, v in sd.items():
    if "num_batches" in k:
      new[k] = v
      continue
    coll, path = kmap[k]
    value = to_torch_layout(np.asarray(_get(variables[coll], path), np.float32))
    if tuple(value.shape) != tuple(v.shape):
      raise ValueError(f"copy_into_torch: {k}: graspjax {value.shape} vs torch {tuple(v.shape)}")
    new[k] = torch.from_numpy(np.ascontiguousarray(value))
  net.load_state_dict(new)


def torch_step_fn(net, cfg, batch):
  """A closure running one full torch train step on ``batch`` (numpy); returns
  ``(loss, grad_norm)`` floats. ``step(record=True)`` also returns the unclipped
  gradients ``{name: ndarray}``."""
  import torch

  o = cfg.optim
  opt = torch.optim.Adam(net.parameters(), lr=o.learning_rate, betas=(o.b1, o.b2), eps=o.eps)
  if o.weight_decay > 0 or o.schedule not in ("step", "constant", "cosine"):
    raise ValueError("torch_step_fn: only plain Adam is mirrored")
  rgb = torch.from_numpy(np.ascontiguousarray(batch["rgb"]))
  target = torch.from_numpy(np.ascontiguousarray(batch["avh"].transpose(0, 3, 1, 2)))
  mean = torch.tensor(cfg.model.rgb_mean, dtype=torch.float32).view(1, 3, 1, 1)
  std = torch.tensor(cfg.model.rgb_std, dtype=torch.float32).view(1, 3, 1, 1)
  lr_of_step = _lr_schedule(cfg)
  state = {"step": 0}

  def loss_fn(out):
    if cfg.loss.kind == "l2":
      return torch.mean((out - target) ** 2)
    if cfg.loss.kind == "bce":
      pw = torch.tensor(cfg.loss.pos_weight)
      return torch.nn.functional.binary_cross_entropy_with_logits(out, target, pos_weight=pw)
    raise ValueError(f"torch_step_fn: loss {cfg.loss.kind!r} is not mirrored")

  def step(record=False):
    for g in opt.param_groups:
      g["lr"] = lr_of_step(state["step"])
    opt.zero_grad(set_to_none=True)
    x = (rgb.permute(0, 3, 1, 2).float() / 255.0 - mean) / std
    loss = loss_fn(net(x))
    loss.backward()
    norm = torch.sqrt(sum(torch.sum(p.grad * p.grad) for p in net.parameters()))
    grads = {k: p.grad.detach().clone().numpy() for k, p in net.named_parameters()} if record else None
    if o.grad_clip_norm > 0:  # optax.clip_by_global_norm: g * c / max(|g|, c)
      scale = o.grad_clip_norm / torch.clamp(norm, min=o.grad_clip_norm)
      for p in net.parameters():
        p.grad.mul_(scale)
    opt.step()
    state["step"] += 1
    if record:
      return float(loss), float(norm), grads
    return float(loss), float(norm)

  return step


def _lr_schedule(cfg):
  from graspjax.avn import trainer as train

  sched = train.learning_rate_schedule(cfg)
  return lambda step: float(sched(step))


def jax_grads(state, batch, cfg):
  """Loss and gradients of graspjax's train-step loss at ``state`` (same code path as
  ``train.train_step``'s ``loss_fn``)."""
  import jax

  from graspjax.avn import network as avn
  from graspjax.avn import labels
  from graspjax.avn import losses

  def loss_fn(params, batch):
    targets = labels.avh_from_batch(batch, cfg.labels)
    logits, _ = avn.apply({"params": params, "batch_stats": state.batch_stats}, batch, cfg.model, train=True)
    mask = batch["valid"].astype("float32")[:, None, None, None]
    return losses.avh_loss(logits, targets, cfg.loss, mask)

  loss, grads = jax.jit(jax.value_and_grad(loss_fn))(state.params, batch)
  return float(loss), jax.tree.map(np.asarray, grads)


def rel_err(a, b) -> float:
  return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-30))


def compare_preset(name: str, paper_batch: int, reps: int, smoke: bool = False) -> dict:
  import jax
  import torch

  import train as train_bench
  from graspjax.avn import trainer as train

  threads = os.cpu_count() or 1
  torch.set_num_threads(threads)
  cfg = train_bench._preset_config(name, paper_batch, "cpu")
  cfg = train.config_lib.apply_overrides(cfg, ["mesh_shape=[1]", "model.dtype=float32"])
  if smoke:  # for the test: no warm-up, so the first step moves the parameters
    cfg = train.config_lib.apply_overrides(cfg, ["optim.warmup_steps=0"])
  mesh = train.make_mesh(cfg)
  state, shardings = train.create_state(cfg, mesh)
  batch_np = train._RandomBatches(cfg, True)(0)
  batch = jax.device_put(batch_np, train.batch_sharding(mesh))
  params0 = jax.tree.map(np.asarray, state.params)
  variables = {"params": params0, "batch_stats": jax.tree.map(np.asarray, state.batch_stats)}
  net = torch_model(cfg).train()
  copy_into_torch(net, variables, cfg)
  kmap = key_map(cfg)
  named = dict(net.named_parameters())

  # 1. loss and gradients at the same weights
  loss_j, grads_j = jax_grads(state, batch, cfg)
  step_t = torch_step_fn(net, cfg, batch_np)
  loss_t, norm_t, grads_t = step_t(record=True)  # one full step: params move
  grad_err = {k: rel_err(to_torch_layout(_get(grads_j, kmap[k][1])), grads_t[k]) for k in named}
  norm_j = float(np.sqrt(sum(np.sum(np.square(g)) for g in jax.tree.leaves(grads_j))))
  # 2. parameters after one optimiser step
  step = train.make_train_step(cfg, shardings)
  rng = jax.random.key(0)
  t = time.perf_counter()
  step_c = step.lower(state, batch, rng).compile()
  compile_s = time.perf_counter() - t
  cost = step_c.cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  state, metrics = step_c(state, batch, rng)
  params1 = jax.tree.map(np.asarray, state.params)
  moved = {k: float(np.max(np.abs(to_torch_layout(_get(params1, kmap[k][1]) - _get(params0, kmap[k][1])))))
           for k in named}
  param_err = {k: float(np.max(np.abs(to_torch_layout(_get(params1, kmap[k][1])) - p.detach().numpy())))
               / max(moved[k], 1e-30) for k, p in named.items()}
  lr0 = float(metrics["learning_rate"])
  close = sum(int(np.sum(np.abs(to_torch_layout(_get(params1, kmap[k][1])) - p.detach().numpy())
                         <= 1e-3 * max(lr0, 1e-30))) for k, p in named.items())
  total = sum(p.numel() for p in named.values())
  worst_grad = max(grad_err, key=grad_err.get)
  worst_param = max(param_err, key=param_err.get)
  agreement = {
    "loss_jax": loss_j, "loss_torch": loss_t, "loss_rel_diff": abs(loss_j - loss_t) / abs(loss_t),
    "loss_jax_train_step": float(metrics["loss"]),
    "grad_norm_jax": norm_j, "grad_norm_torch": norm_t,
    "grad_max_rel_err_worst_tensor": grad_err[worst_grad], "grad_worst_tensor": worst_grad,
    "grad_median_rel_err": float(np.median(list(grad_err.values()))),
    "params_after_step_err_over_update_worst": param_err[worst_param], "params_worst_tensor": worst_param,
    "params_after_step_err_over_update_by_tensor": param_err,
    "params_after_step_fraction_within_1e-3_lr": close / total,
    "tensors_compared": len(grad_err),
    "grad_rel_err_by_tensor": grad_err,
    "learning_rate_step0": float(metrics["learning_rate"]),
  }

  # 3. interleaved timing of the full step
  def run_jax():
    nonlocal state
    state, m = step_c(state, batch, rng)
    jax.block_until_ready(m["loss"])

  times = {"jax": [], "torch": []}
  for _ in range(3):  # warm-up both (torch's CPU kernels settle over the first steps)
    run_jax()
    step_t()
  uptime = [subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()]
  for _ in range(reps):
    t = time.perf_counter()
    run_jax()
    times["jax"].append(time.perf_counter() - t)
    t = time.perf_counter()
    step_t()
    times["torch"].append(time.perf_counter() - t)
  uptime.append(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
  med = {k: float(np.median(v)) for k, v in times.items()}
  b = cfg.batch_size
  return {
    "preset": name, "encoder": cfg.model.encoder, "image_hw": list(cfg.image_hw),
    "classes": cfg.model.num_classes, "batch": b, "dtype": "float32", "loss": cfg.loss.kind,
    "params": train.count_parameters(state.params),
    "threads_both": threads, "torch": torch.__version__, "jax": jax.__version__,
    "jax_compile_s": round(compile_s, 1), "xla_flops_per_step": float(cost.get("flops", float("nan"))),
    "agreement": agreement, "reps_interleaved": reps, "times_s": times,
    "jax_step_s": med["jax"], "torch_step_s": med["torch"],
    "jax_images_per_s": b / med["jax"], "torch_images_per_s": b / med["torch"],
    "torch_over_jax_step_time": med["torch"] / med["jax"], "uptime_before_after": uptime,
  }


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--presets", default="tiny,paper")
  ap.add_argument("--paper-batch", type=int, default=2)
  ap.add_argument("--reps", type=int, default=5)
  ap.add_argument("--smoke", action="store_true", help="no learning-rate warm-up (the test's setting)")
  ap.add_argument("--out", default="")
  args = ap.parse_args(argv)
  try:
    import torch  # noqa: F401
  except ImportError:
    print(json.dumps({"benchmark": "train_torch", "skipped": "torch is not installed"}))
    return 0
  out = {"benchmark": "train_torch", "cpu_count": os.cpu_count(), "results": []}
  for name in [p for p in args.presets.split(",") if p]:
    out["results"].append(compare_preset(name, args.paper_batch, args.reps, args.smoke))
    print(json.dumps(out["results"][-1]["agreement"]), file=sys.stderr, flush=True)
  text = json.dumps(out, indent=2)
  print(text)
  if args.out:
    from graspjax.io import atomic_write_text

    atomic_write_text(args.out, text + "\n")
  return 0


if __name__ == "__main__":
  sys.exit(main())
