"""Benchmark of the AVN train step: images/s and achieved FLOP/s, JAX vs PyTorch.

  .venv/bin/python experiments/benchmarks/train.py [--presets tiny,paper] [--steps 5]
      [--paper-batch 2] [--torch-python .venv-torch/bin/python] [--parity resnet50]
      [--out result.json]

Prints one JSON object. For each preset ('tiny' = experiments/configs/train_tiny.py,
'paper' = train_graspnet.py: ResNet-50, 384x288, V*A = 360; float32 on CPU, bfloat16 on
GPU; its batch is --paper-batch, small on a CPU) it jits the real ``train_step``, reads
the step's FLOPs from XLA's cost analysis (``lower(...).compile().cost_analysis()``),
times ``--steps`` steps after a warm-up, and reports images/s and achieved FLOP/s; on a
GPU also the model FLOPs utilisation against the chip's dense bf16 peak.

When a Python with torch is given (``--torch-python``; a separate venv, never the project
one), the same architecture's train step (same encoder / decoder / head, same loss,
Adam) runs in PyTorch on the CPU in a subprocess of this run, and the JSON gives
``jax_over_torch`` = JAX images/s / torch images/s for each preset. The torch model
code lives in this file only (``_torch_worker``), which imports no JAX. Its modules carry
torchvision's names, so ``--parity resnet50`` also loads the twin's random weights with
``graspjax.avn.network.load_torchvision_resnet`` and reports the relative error of every encoder
stage (eval-mode BN with random statistics).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

# dense bf16 peak FLOP/s per chip for the MFU line (vendor datasheets)
PEAK_BF16 = {"H100": 989e12, "H200": 989e12, "A100": 312e12}


def _preset_config(name: str, paper_batch: int, platform: str):
  sys.path.insert(0, str(REPO))
  from graspjax import config as config_lib

  if name == "tiny":
    cfg = config_lib.load_config(REPO / "experiments/configs/train_tiny.py", ["source=random", "progress=false"])
  elif name == "paper":
    dtype = "bfloat16" if platform == "gpu" else "float32"
    cfg = config_lib.load_config(
      REPO / "experiments/configs/train_graspnet.py",
      ["source=random", "progress=false", f"data.batch_size={paper_batch}", f"model.dtype={dtype}", "init_from="],
    )
  else:
    raise SystemExit(f"unknown preset {name!r} (tiny, paper)")
  return cfg


def _bench_jax(name: str, steps: int, paper_batch: int) -> dict:
  import jax

  from graspjax.avn import trainer as train

  platform = jax.default_backend()
  cfg = _preset_config(name, paper_batch, platform)
  if cfg.batch_size % jax.device_count():
    cfg = train.config_lib.apply_overrides(cfg, ["mesh_shape=[1]"])
  mesh = train.make_mesh(cfg)
  state, shardings = train.create_state(cfg, mesh)
  it = train.random_iterator(cfg, mesh)
  batch = next(it)
  step = train.make_train_step(cfg, shardings)
  rng = jax.random.key(0)
  t0 = time.perf_counter()
  compiled = step.lower(state, batch, rng).compile()
  compile_s = time.perf_counter() - t0
  cost = compiled.cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  flops = float(cost.get("flops", float("nan")))
  state, m = compiled(state, batch, rng)  # warm-up
  jax.block_until_ready(m)
  t0 = time.perf_counter()
  for _ in range(steps):
    state, m = compiled(state, batch, rng)
  jax.block_until_ready(m)
  dt = (time.perf_counter() - t0) / steps
  out = {
    "preset": name,
    "encoder": cfg.model.encoder,
    "image_hw": list(cfg.image_hw),
    "classes": cfg.model.num_classes,
    "batch": cfg.batch_size,
    "dtype": cfg.model.dtype,
    "params": train.count_parameters(state.params),
    "compile_s": round(compile_s, 2),
    "step_s": dt,
    "images_per_s": cfg.batch_size / dt,
    "flops_per_step_xla": flops,
    "achieved_flops_per_s": flops / dt,
  }
  kind = jax.devices()[0].device_kind
  if platform == "gpu":
    peak = next((v for k, v in PEAK_BF16.items() if k in kind), None)
    if peak:
      out["mfu_bf16"] = flops / dt / peak
  return out


def _run_torch(torch_python: str, cfgs: dict, steps: int, threads: int) -> dict:
  spec = json.dumps({"configs": cfgs, "steps": steps, "threads": threads})
  proc = subprocess.run([torch_python, __file__, "--torch-worker", spec], capture_output=True, text=True,
                        timeout=3600, env={**os.environ, "PYTHONPATH": ""})
  if proc.returncode != 0:
    return {"error": proc.stderr[-2000:]}
  return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------- PyTorch twin


def _torch_worker(spec: dict) -> dict:
  """The AVN architecture and train step in PyTorch (CPU), same shapes and loss."""
  import torch
  import torch.nn as tnn

  torch.set_num_threads(spec["threads"])

  # torchvision's module names (conv1, bn1, layer1.0.conv1, layer1.0.downsample.0, ...),
  # so this twin's state_dict loads into graspjax.avn.network.load_torchvision_resnet as is
  class Block(tnn.Module):
    def __init__(self, kind, cin, width, stride):
      super().__init__()
      self.kind = kind
      out = width if kind == "basic" else width * 4
      if kind == "basic":
        self.conv1, self.bn1 = tnn.Conv2d(cin, width, 3, stride, 1, bias=False), tnn.BatchNorm2d(width)
        self.conv2, self.bn2 = tnn.Conv2d(width, width, 3, 1, 1, bias=False), tnn.BatchNorm2d(width)
      else:
        self.conv1, self.bn1 = tnn.Conv2d(cin, width, 1, 1, 0, bias=False), tnn.BatchNorm2d(width)
        self.conv2, self.bn2 = tnn.Conv2d(width, width, 3, stride, 1, bias=False), tnn.BatchNorm2d(width)
        self.conv3, self.bn3 = tnn.Conv2d(width, out, 1, 1, 0, bias=False), tnn.BatchNorm2d(out)
      self.downsample = None
      if stride != 1 or cin != out:
        self.downsample = tnn.Sequential(tnn.Conv2d(cin, out, 1, stride, 0, bias=False), tnn.BatchNorm2d(out))
      self.out = out

    def forward(self, x):
      y = torch.relu(self.bn1(self.conv1(x)))
      if self.kind == "basic":
        y = self.bn2(self.conv2(y))
      else:
        y = torch.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
      return torch.relu(y + (x if self.downsample is None else self.downsample(x)))

  encoders = {"tiny": ("basic", (1, 1, 1, 1)), "resnet18": ("basic", (2, 2, 2, 2)),
              "resnet34": ("basic", (3, 4, 6, 3)), "resnet50": ("bottleneck", (3, 4, 6, 3))}

  class AVN(tnn.Module):
    def __init__(self, c):
      super().__init__()
      kind, blocks = encoders[c["encoder"]]
      w = c["width"]
      self.conv1, self.bn1 = tnn.Conv2d(3, w, 7, 2, 3, bias=False), tnn.BatchNorm2d(w)
      self.maxpool = tnn.MaxPool2d(3, 2, 1)
      cin = w
      for i, n in enumerate(blocks):
        layer = []
        for j in range(n):
          layer.append(Block(kind, cin, w * 2**i, 2 if (i > 0 and j == 0) else 1))
          cin = layer[-1].out
        setattr(self, f"layer{i + 1}", tnn.Sequential(*layer))
      dec = [tnn.PixelShuffle(2)]
      cin //= 4
      for d in c["decoder_widths"]:
        dec += [tnn.Conv2d(cin, d, 3, 1, 1, bias=False), tnn.BatchNorm2d(d), tnn.ReLU(inplace=True),
                tnn.PixelShuffle(2)]
        cin = d // 4
      k = c["head_kernel"]
      dec.append(tnn.Conv2d(cin, c["classes"], k, 1, k // 2))
      self.decoder = tnn.Sequential(*dec)

    def stages(self, x):
      x = self.maxpool(torch.relu(self.bn1(self.conv1(x))))
      out = {"stem": x}
      for i in range(1, 5):
        x = getattr(self, f"layer{i}")(x)
        out[f"stage{i}"] = x
      return out

    def forward(self, x):
      return self.decoder(self.stages(x)["stage4"])

  build = AVN

  if spec.get("build_only"):
    return AVN(spec["config"])
  results = {}
  for name, c in spec["configs"].items():
    torch.manual_seed(0)
    net = build(c).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    h, w = c["image_hw"]
    x = torch.randn(c["batch"], 3, h, w)
    t = (torch.rand(c["batch"], c["classes"], h // 4, w // 4) < 0.02).float()
    if c["loss"] == "l2":
      loss_fn = lambda o: torch.mean((o - t) ** 2)  # noqa: E731
    else:
      pw = torch.tensor(c["pos_weight"])
      loss_fn = lambda o: tnn.functional.binary_cross_entropy_with_logits(o, t, pos_weight=pw)  # noqa: E731

    def step():
      opt.zero_grad(set_to_none=True)
      loss = loss_fn(net(x))
      loss.backward()
      opt.step()
      return loss

    step()
    t0 = time.perf_counter()
    for _ in range(spec["steps"]):
      step()
    dt = (time.perf_counter() - t0) / spec["steps"]
    results[name] = {"step_s": dt, "images_per_s": c["batch"] / dt,
                     "params": sum(p.numel() for p in net.parameters())}
  import platform

  return {"torch": torch.__version__, "threads": spec["threads"], "cpu": platform.processor() or platform.machine(),
          "results": results}


def _torch_export(spec: dict) -> None:
  """Random-weight twin (eval mode, random BN statistics): state_dict, input, stages -> npz."""
  import numpy as np
  import torch

  torch.manual_seed(0)
  net = _torch_worker({**spec, "build_only": True})
  with torch.no_grad():
    for m in net.modules():
      if isinstance(m, torch.nn.BatchNorm2d):
        m.running_mean.uniform_(-0.2, 0.2)
        m.running_var.uniform_(0.5, 1.5)
        m.weight.uniform_(0.5, 1.5)
        m.bias.uniform_(-0.2, 0.2)
    net.eval()
    h, w = spec["config"]["image_hw"]
    x = torch.randn(2, 3, h, w)
    stages = net.stages(x)
  arrays = {f"sd/{k}": v.numpy() for k, v in net.state_dict().items() if "num_batches" not in k}
  arrays["x"] = x.numpy()
  arrays.update({f"stage/{k}": v.numpy() for k, v in stages.items()})
  np.savez(spec["out"], **arrays)


def _parity(torch_python: str, encoder: str) -> dict:
  """Encoder stages of graspjax.avn.network vs the torch twin with the same (torchvision-layout) weights."""
  import tempfile

  import jax
  import jax.numpy as jnp
  import numpy as np

  from graspjax.avn import network as avn

  cfg = avn.AVNConfig(encoder=encoder, dtype="float32", num_views=2, num_angles=2,
                      decoder_widths=(64, 32))
  hw = (64, 96)
  with tempfile.TemporaryDirectory() as d:
    out = os.path.join(d, "twin.npz")
    spec = {"config": {"encoder": encoder, "width": 64, "decoder_widths": [64, 32], "head_kernel": 3,
                       "classes": 4, "image_hw": list(hw)}, "out": out, "threads": os.cpu_count() or 1}
    proc = subprocess.run([torch_python, __file__, "--torch-export", json.dumps(spec)], capture_output=True,
                          text=True, timeout=1200, env={**os.environ, "PYTHONPATH": ""})
    if proc.returncode != 0:
      return {"error": proc.stderr[-2000:]}
    z = dict(np.load(out))
    sd = {k[3:]: v for k, v in z.items() if k.startswith("sd/") and not k.startswith("sd/decoder")}
    np.savez(os.path.join(d, "sd.npz"), **sd)
    variables = avn.load_torchvision_resnet(os.path.join(d, "sd.npz"), avn.init(jax.random.key(0), cfg, hw), cfg)
  _, aux = avn.apply_streams(variables, {"rgb": jnp.asarray(z["x"].transpose(0, 2, 3, 1))}, cfg, train=False)
  res = {}
  for name in ("stem", "stage1", "stage2", "stage3", "stage4"):
    ref = z[f"stage/{name}"].transpose(0, 2, 3, 1)
    got = np.asarray(aux["stages"]["rgb"][name])
    res[name] = float(np.max(np.abs(got - ref)) / max(np.max(np.abs(ref)), 1e-12))
  return {"encoder": encoder, "max_abs_err_over_max_abs": res}


def main() -> None:
  if len(sys.argv) > 2 and sys.argv[1] == "--torch-worker":
    print(json.dumps(_torch_worker(json.loads(sys.argv[2]))))
    return
  if len(sys.argv) > 2 and sys.argv[1] == "--torch-export":
    _torch_export(json.loads(sys.argv[2]))
    return
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--presets", default="tiny,paper")
  ap.add_argument("--steps", type=int, default=5)
  ap.add_argument("--paper-batch", type=int, default=2)
  ap.add_argument("--torch-python", default="", help="python of a venv with torch (CPU) for the PyTorch twin")
  ap.add_argument("--out", default="")
  ap.add_argument("--parity", default="", help="also compare encoder stages with the torch twin: resnet18|resnet50")
  args = ap.parse_args()

  import jax

  device = jax.devices()[0]
  report = {
    "benchmark": "avn_train_step",
    "backend": jax.default_backend(),
    "device": device.device_kind,
    "device_count": jax.device_count(),
    "cpu_count": os.cpu_count(),
    "load_average_at_start": os.getloadavg()[0],
    "jax": jax.__version__,
    "results": [],
  }
  torch_cfgs = {}
  for name in [p for p in args.presets.split(",") if p]:
    r = _bench_jax(name, args.steps, args.paper_batch)
    report["results"].append(r)
    cfg = _preset_config(name, args.paper_batch, jax.default_backend())
    m = cfg.model
    torch_cfgs[name] = {"encoder": m.encoder, "width": m.width, "decoder_widths": list(m.decoder_widths),
                        "head_kernel": m.head_kernel, "classes": m.num_classes, "image_hw": list(cfg.image_hw),
                        "batch": cfg.batch_size, "loss": cfg.loss.kind, "pos_weight": cfg.loss.pos_weight}
  if args.torch_python and jax.default_backend() == "cpu":
    t = _run_torch(args.torch_python, torch_cfgs, args.steps, os.cpu_count() or 1)
    report["torch"] = t
    for r in report["results"]:
      tr = t.get("results", {}).get(r["preset"])
      if tr:
        r["torch_images_per_s"] = tr["images_per_s"]
        r["torch_params"] = tr["params"]
        r["jax_over_torch"] = r["images_per_s"] / tr["images_per_s"]
  if args.parity and args.torch_python:
    report["parity_vs_torch_twin"] = _parity(args.torch_python, args.parity)
  report["load_average_at_end"] = os.getloadavg()[0]
  text = json.dumps(report, indent=2)
  if args.out:
    tmp = Path(args.out).with_suffix(".tmp")
    tmp.write_text(text + "\n")
    os.replace(tmp, args.out)
  print(text)


if __name__ == "__main__":
  main()
