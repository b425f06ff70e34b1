"""Training across processes: 2-process jax.distributed run, SIGKILL + resume.

Both compare the final parameters against an uninterrupted single-process run of the
same config on a 4-device mesh (in this pytest process: 4 of the 8 fake CPU devices).
The other trainers (soft-FAS, point-cloud, GG-CNN, Chu) train in two processes with one
shared workdir the same way (``slow``).
"""

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
from test_train_common import REPO, TINY_CONFIG, TINY_OVERRIDES, tiny_config
from test_training_loop import planar_tables  # noqa: F401 (a fixture)

from graspjax.avn import trainer as train

STEPS = 8
RUN = [f"steps={STEPS}", "checkpoint_every=3", "mesh_shape=[4]", "log_every=2", "optim.learning_rate=1e-3"]

# Each test starts 2-3 extra JAX processes (about a minute each on 2 cores), so they run
# with -m slow; the default run checks each process's rows of the global batches
# (test_pipeline) and kills and resumes every trainer in one process (test_training_loop).
# `-m "not multiprocess"` leaves them out.
pytestmark = [pytest.mark.multiprocess]


def _env(devices: int) -> dict:
  env = dict(os.environ)
  env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
  env["JAX_PLATFORMS"] = "cpu"
  env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
  return env


def _sets(overrides):
  return [a for o in overrides for a in ("--set", o)]


def _final_params(workdir):
  _, variables = train.restore_for_inference(workdir)
  return jax.device_get(variables)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  workdir = tmp_path_factory.mktemp("reference") / "run"
  train.train(tiny_config(*RUN), workdir)
  return _final_params(workdir)


def _assert_same(a, b, rtol=1e-4, atol=5e-5):  # atol: 5% of lr (see test_train.py)
  leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
  assert len(leaves_a) == len(leaves_b)
  for x, y in zip(leaves_a, leaves_b):
    np.testing.assert_allclose(x, y, rtol=rtol, atol=atol)


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


@pytest.mark.slow  # the default run checks each process's rows of the global batches (test_pipeline)
def test_two_processes_match_one(reference, tmp_path):
  workdir = tmp_path / "run"
  port = _free_port()
  cmd = [sys.executable, "-m", "graspjax", "train", "--config", TINY_CONFIG, "--workdir", str(workdir),
         "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
  cmd += _sets(TINY_OVERRIDES + RUN)
  procs = [subprocess.Popen(cmd + ["--process-id", str(i)], env=_env(2), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for i in range(2)]
  outs = [p.communicate(timeout=600)[0] for p in procs]
  for p, out in zip(procs, outs):
    assert p.returncode == 0, out[-3000:]
  # each process fed half of every global batch: the mesh spans both processes
  _assert_same(_final_params(workdir), reference)
  lines = (workdir / "metrics.jsonl").read_text().splitlines()
  assert len([l for l in lines if '"kind": "train"' in l]) == STEPS // 2  # process 0 only


KILLER = textwrap.dedent("""
  import os, signal, sys
  from graspjax import config as config_lib
  from graspjax.avn import trainer as train
  workdir, kill_at, *overrides = sys.argv[1:]
  cfg = config_lib.load_config({config!r}, overrides)
  base, _ = train.make_iterators(cfg, train.make_mesh(cfg))

  class KillAt:  # SIGKILLs this process when asked for batch number `kill_at`
    def __init__(self, it):
      self.it, self.n, self.grain_iterator = it, 0, it.grain_iterator
    def __iter__(self):
      return self
    def __next__(self):
      self.n += 1
      if self.n == int(kill_at):
        os.kill(os.getpid(), signal.SIGKILL)
      return next(self.it)

  train.train(cfg, workdir, train_iterator=KillAt(base))
""").format(config=TINY_CONFIG)


@pytest.mark.slow  # the default run kills and resumes the AVN in one process (test_training_loop)
def test_sigkill_and_resume_matches_uninterrupted(reference, tmp_path):
  workdir = tmp_path / "run"
  overrides = TINY_OVERRIDES + RUN
  killed = subprocess.run([sys.executable, "-c", KILLER, str(workdir), "6", *overrides], env=_env(4),
                          cwd=REPO, capture_output=True, text=True, timeout=600)
  assert killed.returncode == -signal.SIGKILL, killed.stderr[-3000:]
  from graspjax.training.checkpoint import Checkpointer

  with Checkpointer(workdir / "checkpoints") as c:
    saved = c.all_steps()
  # killed while fetching the batch of step 6; the asynchronous save of step 3 may not have
  # finished by then (a kill loses a checkpoint in flight; the resume then starts at 0)
  assert saved in ([], [3]), saved
  resumed = subprocess.run([sys.executable, "-m", "graspjax", "train", "--config", TINY_CONFIG,
                            "--workdir", str(workdir), *_sets(overrides)], env=_env(4), cwd=REPO,
                           capture_output=True, text=True, timeout=600)
  assert resumed.returncode == 0, resumed.stderr[-3000:]
  _assert_same(_final_params(workdir), reference)
  records = [json.loads(l) for l in (workdir / "metrics.jsonl").read_text().splitlines()]
  steps = [r["step"] for r in records if r["kind"] == "train"]
  # first run logged 2, 4; the resumed run 4 (from 3), 6, 8 (or 2, 4, 6, 8 from 0)
  assert steps == ([2, 4, 4, 6, 8] if saved == [3] else [2, 4, 2, 4, 6, 8]), steps


def kind_config(kind, data, devices):
  """The tiny 3-step config of ``kind`` with Adam's eps at 1e-2. A gradient that is zero but
  for float rounding (the bias of a layer that a BatchNorm follows: about 1e-5 here) is
  otherwise normalised by Adam into a step of up to the full learning rate whose sign the
  rounding picks, and the rounding of a sum over 4 devices differs between one process and
  two. The real gradients (1e-3 and more) still move the parameters by a tenth of the
  learning rate or more per step, far beyond the tolerance."""
  import test_training_loop as T

  config = T.make_config(kind, data, devices=devices, steps=3)
  return dataclasses.replace(config, optim=dataclasses.replace(config.optim, eps=1e-2))


TRAINER = textwrap.dedent("""
  import sys
  import jax
  port, pid, kind, workdir, dataset, tables = sys.argv[1:]
  jax.distributed.initialize(f"127.0.0.1:{port}", 2, int(pid))
  import test_training_loop as T
  from test_train_multiprocess import kind_config
  from graspjax import registry
  data = None if kind not in T.DATA_KINDS else (dataset, tables)
  registry.train(kind_config(kind, data, devices=-1), workdir)
""")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["softfas", "pointnet", "ggcnn", "chu"])
def test_two_processes_train_every_kind_like_one(kind, tmp_path, request):
  """Two processes with 2 devices each and one shared workdir train each of the other
  trainers (graspjax.training.loop) as one process on 4 devices does (each process builds
  its rows of the same global batches); every run file is written once."""
  import test_training_loop as T

  from graspjax import registry

  data = (request.getfixturevalue("tiny_dataset"), request.getfixturevalue("planar_tables")) \
      if kind in T.DATA_KINDS else None
  one = registry.train(kind_config(kind, data, devices=4), tmp_path / "one")
  workdir = tmp_path / "two"
  port = _free_port()
  env = _env(2)
  env["PYTHONPATH"] = str(REPO / "tests") + os.pathsep + env["PYTHONPATH"]
  args = [str(port), "PID", kind, str(workdir), *(str(p) for p in (data or ("", "")))]
  procs = [subprocess.Popen([sys.executable, "-c", TRAINER, *[a.replace("PID", str(i)) for a in args]],
                            env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
           for i in range(2)]
  outs = [p.communicate(timeout=900)[0] for p in procs]
  for p, out in zip(procs, outs):
    assert p.returncode == 0, out[-3000:]
  restored = T.restore_params(kind, workdir)
  # Chu et al.'s head sums over many anchors: after 3 steps its parameters differ by up to
  # 6e-5 (6% of its learning rate) between one process and two, from the rounding of the
  # reductions alone (the first losses agree to 1e-7); other batches would differ by 1e-2
  atol = 1e-4 if kind == "chu" else 5e-5
  _assert_same(restored, jax.device_get({"params": one["state"].params, "batch_stats": one["state"].batch_stats}),
               atol=atol)
  env_lines = [json.loads(x) for x in (workdir / "environment.jsonl").read_text().splitlines()]
  assert len(env_lines) == 1 and env_lines[0]["mesh"]["processes"] == 2 and env_lines[0]["mesh"]["devices"] == 4
  records = [json.loads(x) for x in (workdir / "metrics.jsonl").read_text().splitlines()]
  assert [r["step"] for r in records] == [1, 2, 3]  # process 0 only
  first = json.loads((tmp_path / "one" / "metrics.jsonl").read_text().splitlines()[0])
  np.testing.assert_allclose(records[0]["loss"], first["loss"], rtol=1e-5)  # the same batch
