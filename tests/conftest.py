"""Shared test fixtures.

* Fake CPU devices: XLA_FLAGS gets ``--xla_force_host_platform_device_count=8`` before
  JAX starts, so sharding tests see 8 devices.
* ``oracle``: runs code in the separate graspnetAPI environment (it needs numpy < 1.24
  and can never share ours). Found via ``$GRASPNETAPI_PYTHON`` or
  ``~/.cache/graspnetapi-venv/bin/python`` (what ``tools/graspnetapi-venv.sh``
  builds); tests marked ``oracle`` skip with a reason when it is absent, unless
  ``GRASPJAX_REQUIRE_ORACLE=1`` (CI) makes that a failure.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "")
if "xla_force_host_platform_device_count" not in os.environ["XLA_FLAGS"]:
  os.environ["XLA_FLAGS"] += " --xla_force_host_platform_device_count=8"
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import fcntl
import json
import pickle
import subprocess
import textwrap
from pathlib import Path

import pytest

_ORACLE_CANDIDATES = [
  os.environ.get("GRASPNETAPI_PYTHON", ""),
  str(Path.home() / ".cache" / "graspnetapi-venv" / "bin" / "python"),
]


def find_oracle_python() -> str | None:
  for c in _ORACLE_CANDIDATES:
    if c and Path(c).is_file() and os.access(c, os.X_OK):
      return c
  return None


ORACLE_CPU_FEATURES_OFF = "AVX512_SKX" if "avx512f" in (
  Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else "") else ""
"""numpy CPU features the oracle runs without (``NPY_DISABLE_CPU_FEATURES``)."""


class Oracle:
  """Runs a Python snippet in the graspnetAPI environment.

  ``oracle.run(code, **inputs)``: ``inputs`` (arrays travel as .npz, other values
  pickled) are available to ``code`` as the dict
  ``inputs``; ``code`` must assign the dict ``outputs``, which is returned.
  """

  def __init__(self, python: str, tmp: Path):
    self.python = python
    self.tmp = tmp
    self._n = 0

  def run(self, code: str, timeout: float = 1200, **inputs):
    import numpy as np

    self._n += 1
    arrays = self.tmp / f"oracle_in_{self._n}.npz"
    other = self.tmp / f"oracle_in_{self._n}.pkl"
    out = self.tmp / f"oracle_out_{self._n}.pkl"
    # numpy 2 pickles do not load under numpy 1.23: arrays travel as .npz
    arr = {k: np.asarray(v) for k, v in inputs.items() if hasattr(v, "__array__")}
    for v in arr.values():
      if v.dtype == object:
        raise TypeError("object arrays cannot cross to the oracle environment")
    np.savez(arrays, **arr)
    with open(other, "wb") as f:
      pickle.dump({k: v for k, v in inputs.items() if k not in arr}, f, protocol=4)
    script = (
      "import pickle, sys, warnings, logging\n"
      "import numpy as np\n"
      "warnings.filterwarnings('ignore'); logging.disable(logging.WARNING)\n"
      f"inputs = pickle.load(open({str(other)!r}, 'rb'))\n"
      f"inputs.update(dict(np.load({str(arrays)!r})))\n"
      + textwrap.dedent(code)
      + f"\npickle.dump(outputs, open({str(out)!r}, 'wb'), protocol=4)\n"
    )
    proc = subprocess.run(
      [self.python, "-c", script], capture_output=True, text=True, timeout=timeout,
      env={**os.environ, "XLA_FLAGS": "", "PYTHONPATH": "",
           # the C library's math functions, not SVML's: graspnetAPI's numpy (1.23) calls SVML
           # on AVX-512 CPUs, whose acos differs by an ulp at the ties our evaluator decides
           # with the C library's (graspjax.evaluation.force_closure.settle_cone_ties)
           "NPY_DISABLE_CPU_FEATURES": ORACLE_CPU_FEATURES_OFF},
    )
    if proc.returncode != 0:
      raise RuntimeError(f"oracle script failed (rc={proc.returncode}):\n{proc.stderr[-4000:]}")
    import warnings

    with warnings.catch_warnings():
      warnings.simplefilter("ignore")  # numpy 2 reading numpy 1 pickles warns about numpy.core
      with open(out, "rb") as f:
        return pickle.load(f)


@pytest.fixture(scope="session")
def oracle(tmp_path_factory) -> Oracle:
  python = find_oracle_python()
  if python is None:
    msg = (
      "graspnetAPI environment not found: build it with tools/graspnetapi-venv.sh "
      "or set GRASPNETAPI_PYTHON"
    )
    if os.environ.get("GRASPJAX_REQUIRE_ORACLE") == "1":
      pytest.fail(msg)
    pytest.skip(msg)
  return Oracle(python, tmp_path_factory.mktemp("oracle"))


def pytest_collection_modifyitems(config, items):
  for item in items:
    if "oracle" in item.fixturenames and not item.get_closest_marker("oracle"):
      item.add_marker(pytest.mark.oracle)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
  """A complete synthetic GraspNet-layout dataset (preset ``test``, seed 0), made once per
  session: scenes 0 (train) and 100 (test_seen), 3 train objects (2-3 per scene), both
  cameras, 256 frames each at 160x90, 16 grasp points per object (see
  data_tools/presets.py). ``$GRASPJAX_TEST_DATASET=DIR`` makes (or resumes) it in DIR
  instead, so it survives between sessions. Tests must not modify it (copy first)."""
  from data_tools.make_dataset import make_dataset
  from data_tools.presets import get_preset

  env = os.environ.get("GRASPJAX_TEST_DATASET")
  # under xdist the workers share one copy: the first to arrive makes it, the others wait on
  # the lock and then find it complete (dataset.json has its counts once the run finished)
  if env:
    root = Path(env)
  elif os.environ.get("PYTEST_XDIST_WORKER"):
    root = tmp_path_factory.getbasetemp().parent / "tiny_dataset"
  else:
    root = tmp_path_factory.mktemp("tiny_dataset")
  root.mkdir(parents=True, exist_ok=True)
  with open(root.parent / f".{root.name}.lock", "w") as lock:
    fcntl.flock(lock, fcntl.LOCK_EX)
    try:
      info = root / "dataset.json"
      if env or not (info.is_file() and "counts" in json.loads(info.read_text())):
        make_dataset(root, get_preset("test"), seed=0, workers=2, progress=False)
    finally:
      fcntl.flock(lock, fcntl.LOCK_UN)
  return root
