"""Engines: what a task asks for, what its worker is given, and how a wave fails.

The Ray tests run one local Ray instance for the module that declares fake accelerators
(2 CPUs, 2 GPUs and a TPU resource on a CPU machine, as Ray allows): a task that asks for
a GPU is scheduled and sees ``CUDA_VISIBLE_DEVICES``, but JAX in it has only CPU devices,
which is exactly the mismatch the accelerator check must report.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from graspjax import engines as E
from graspjax.sweep import runner as runner_lib
from graspjax.sweep import stages as stages_lib


@dataclasses.dataclass(frozen=True)
class _Cfg:
  """A stand-in stage config (a dataclass, as the stages expect)."""

  name: str = "tiny"


def _stages(dataset: stages_lib.DatasetRef):
  tables = stages_lib.TablesStage(dataset, "realsense", _Cfg("tables"))
  train = stages_lib.TrainStage(dataset, tables, _Cfg("train"))
  dump = stages_lib.DumpStage(dataset, ("seen",), _Cfg("dump"), model=train)
  evaluate = stages_lib.EvaluateStage(dataset, dump, "realsense", ("seen",), _Cfg("eval"))
  return {"tables": tables, "train": train, "dump": dump, "evaluate": evaluate}


# ----------------------------------------------------------------------------- no Ray needed


def test_stage_kinds_declare_cpus_or_the_accelerator():
  st = _stages(stages_lib.DatasetRef("ds", "digest"))
  gpu = E.Placement(accelerator="gpu", accelerators=0.5, cpus=2, accelerator_cpus=4,
                    memory=E.parse_bytes("2G"))
  assert st["train"].resources(gpu) == E.Resources(cpus=4, gpus=0.5, memory=2**31)
  assert st["dump"].resources(gpu) == st["train"].resources(gpu)
  for kind in ("tables", "evaluate"):
    assert st[kind].resources(gpu) == E.Resources(cpus=2, memory=2**31)
  tpu = E.Placement(accelerator="tpu", accelerators=4)
  assert st["train"].resources(tpu).ray_options() == {"num_cpus": 1.0, "num_gpus": 0.0,
                                                      "resources": {"TPU": 4.0}}
  assert st["train"].resources(E.Placement()) == E.Resources()  # no accelerator: CPUs
  assert st["train"].resources(E.Placement(accelerator="A100")).wants() == ("A100", 1.0)
  assert E.Resources(cpus=2, gpus=1, memory=5).ray_options() == {
    "num_cpus": 2, "num_gpus": 1, "memory": 5}


def test_bad_resources_and_specs_are_clear_errors():
  with pytest.raises(E.EngineError, match="accelerators 0.0 go together"):
    E.Resources(accelerator="TPU")
  with pytest.raises(E.EngineError, match="not both"):
    E.Resources(gpus=1, accelerator="TPU", accelerators=1)
  with pytest.raises(E.EngineError, match="cpus must be >= 0"):
    E.Resources(cpus=-1)
  with pytest.raises(E.EngineError, match="unknown setting 'gpus'"):
    E.make_engine("ray:auto,gpus=1")
  with pytest.raises(E.EngineError, match="retry_errors='maybe': expected true/false"):
    E.make_engine("ray,retry_errors=maybe")
  with pytest.raises(E.EngineError, match="memory='lots': expected bytes"):
    E.make_engine("ray:memory=lots")
  with pytest.raises(E.EngineError, match="package='copy'"):
    E.make_engine("ray:package=copy")
  with pytest.raises(E.EngineError, match="two addresses"):
    E.make_engine("ray:auto,ray://head:10001")


def test_ray_specs_carry_the_placement_and_the_policy():
  e = E.make_engine("ray:ray://head:10001,accelerator=gpu,accelerator_cpus=8,cpus=2,memory=1G,"
                    "retries=2,retry_errors=true,package=upload,log=false,check=off,pin=no")
  assert repr(e) == "ray:ray://head:10001,accelerator=gpu"
  assert isinstance(e, E.RayEngine) and e.address == "ray://head:10001"
  assert e.placement == E.Placement("gpu", 1.0, 2.0, 8.0, 2**30)
  assert (e.retries, e.retry_errors, e.package, e.log_to_driver, e.check, e.pin) == (
    2, True, "upload", False, False, False)
  plain = E.make_engine("ray:accelerator=tpu")
  assert plain.placement.accelerated().wants() == ("TPU", 1.0) and plain.check and plain.pin
  assert plain.log_to_driver and plain.package == "installed" and plain.retries is None
  assert E.make_engine("ray,cpus=3").placement.cpu() == E.Resources(cpus=3)


def test_retries_are_explicit_and_reach_the_options():
  e = E.RayEngine(placement=E.Placement(accelerator="gpu"))
  gpu, cpu = e.placement.accelerated(), e.placement.cpu()
  assert e.default_retries(gpu) == 0 and e.default_retries(cpu) == 1
  opts = e.options(gpu, e.default_retries(gpu))
  assert (opts["num_gpus"], opts["max_retries"], opts["retry_exceptions"]) == (1.0, 0, False)
  assert set(opts["runtime_env"]) == {"env_vars"}
  assert E.RayEngine(retries=3).default_retries(gpu) == 3
  up = E.RayEngine.py_modules()
  assert [Path(p).name for p in up] == ["graspjax", "data_tools"]
  assert all((Path(p) / "__init__.py").is_file() for p in up)


def test_thread_env_caps_every_pool_to_the_cpus_given():
  one = E.Resources(cpus=1.5).thread_env()
  assert one["XLA_FLAGS"] == "${XLA_FLAGS} --xla_cpu_multi_thread_eigen=false"
  assert all(one[v] == "1" for v in E.THREAD_VARIABLES) and one["JAX_PLATFORMS"] == "cpu"
  four = E.Resources(cpus=4, gpus=0.5).thread_env()
  assert "XLA_FLAGS" not in four  # NPROC sizes XLA's pool
  assert four["NPROC"] == four["OMP_NUM_THREADS"] == "4" and "JAX_PLATFORMS" not in four
  assert four["XLA_PYTHON_CLIENT_MEM_FRACTION"] == "0.375"
  assert "XLA_PYTHON_CLIENT_MEM_FRACTION" not in E.Resources(gpus=1).thread_env()


def test_pinned_cpus_hands_out_distinct_cpus_and_restores_the_mask(tmp_path):
  allowed = os.sched_getaffinity(0)
  if len(allowed) < 2:
    pytest.skip("needs 2 CPUs")
  with E.pinned_cpus(1, tmp_path) as first:
    assert first is not None and len(first) == 1 and os.sched_getaffinity(0) == first
    code = (f"import os\nos.sched_setaffinity(0, {sorted(allowed)})\n"  # a sibling's mask
            f"from graspjax import engines as E\nwith E.pinned_cpus(1, {str(tmp_path)!r}) as c:\n"
            f"  print(sorted(c))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    second = set(json.loads(other.stdout))  # another task's process on this node
    assert len(second) == 1 and second.isdisjoint(first) and second <= allowed
    with E.pinned_cpus(len(allowed), tmp_path) as whole:
      assert whole is None  # asks for every CPU: nothing to pin
  assert os.sched_getaffinity(0) == allowed


def test_the_accelerator_check_names_what_was_asked_and_what_jax_sees(monkeypatch):
  pytest.importorskip("jax")
  E.check_accelerator(E.Resources(cpus=4), "tables stage t")  # CPUs only: nothing to check
  monkeypatch.setenv("JAX_PLATFORMS", "cpu")
  tpu = E.Placement(accelerator="tpu", accelerators=4).accelerated()
  with pytest.raises(E.AcceleratorMissing, match=r"^dump stage d: asked for 4 TPU but JAX sees "
                                                 r"only CPU devices; install jax\[tpu\] on the "
                                                 r"workers \(and unset JAX_PLATFORMS=cpu\)$"):
    E.check_accelerator(tpu, "dump stage d")
  monkeypatch.delenv("JAX_PLATFORMS")
  custom = E.Resources(accelerator="A100", accelerators=1)
  with pytest.raises(E.AcceleratorMissing, match=r"asked for 1 A100 but JAX sees only CPU "
                                                 r"devices; give the workers a JAX backend"):
    E.check_accelerator(custom, "train stage t")


def test_the_local_engine_ignores_placement():
  e = E.make_engine("local")
  assert E.run_all(e, abs, [-1, 2], resources=E.Resources(gpus=1), retries=0,
                   names=["a", "b"]) == [1, 2]


def test_a_worker_computing_another_key_fails_naming_both_versions(tmp_path):
  ctx, st = _context(tmp_path)
  job = (ctx, st["tables"], "tables-0123", "0.0.9+older")
  with pytest.raises(runner_lib.SweepError, match=r"^tables stage tables-0123: this worker "
                                                  r"computes key tables-\w+ with graspjax .*, "
                                                  r"the sweep 0.0.9\+older"):
    runner_lib._run_stage_job(job)
  assert not ctx.stage_dir(st["tables"]).exists()
  good = (ctx, st["tables"], st["tables"].key, "any")
  assert runner_lib._run_stage_job(good)["kind"] == "tables"


# ----------------------------------------------------------------------------- Ray

@pytest.fixture(scope="module")
def cluster():
  """One local Ray instance with fake accelerators for the module."""
  ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'graspjax[ray]')")
  ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # tests/ is not importable
  ray.init(num_cpus=2, num_gpus=2, resources={"TPU": 1}, include_dashboard=False,
           log_to_driver=False)
  try:
    yield ray
  finally:
    ray.shutdown()


def _probe(item):
  """What a worker was given."""
  import ray

  names = E.THREAD_VARIABLES + ("XLA_FLAGS", "JAX_PLATFORMS", "CUDA_VISIBLE_DEVICES")
  return {"item": item, "assigned": ray.get_runtime_context().get_assigned_resources(),
          "env": {k: os.environ.get(k) for k in names}, "affinity": len(os.sched_getaffinity(0))}


def test_tasks_get_what_they_ask_for_and_their_thread_caps(cluster):
  e = E.RayEngine(placement=E.Placement(accelerator="gpu"), check=False)
  res = [e.placement.accelerated(), e.placement.cpu(), E.Resources(cpus=2)]
  gpu, cpu, two = E.run_all(e, _probe, ["train", "tables", "wide"], resources=res)
  assert gpu["assigned"] == {"CPU": 1.0, "GPU": 1.0}
  assert gpu["env"]["CUDA_VISIBLE_DEVICES"] in ("0", "1")
  assert cpu["assigned"] == {"CPU": 1.0} and not cpu["env"]["CUDA_VISIBLE_DEVICES"]
  assert two["assigned"] == {"CPU": 2.0}
  for r, n in ((gpu, "1"), (cpu, "1"), (two, "2")):
    assert all(r["env"][v] == n for v in E.THREAD_VARIABLES), r["env"]
    flags = r["env"]["XLA_FLAGS"].split()  # the worker's own flags (8 test devices) kept in front
    assert flags[:-1 if n == "1" else None] == os.environ["XLA_FLAGS"].split()
    assert ("--xla_cpu_multi_thread_eigen=false" in flags) == (n == "1")
  if len(os.sched_getaffinity(0)) == 2:  # pinned to one CPU; two CPUs cover the machine
    assert (gpu["affinity"], cpu["affinity"], two["affinity"]) == (1, 1, 2)


_BACKEND = '''
import os
import ray


class Probe:
  def _given(self, kind):
    assigned = ray.get_runtime_context().get_assigned_resources() if ray.is_initialized() else None
    return {"kind": kind, "assigned": assigned, "omp": os.environ.get("OMP_NUM_THREADS")}

  def tables(self, dataset, camera, config, out):
    return self._given("tables")

  def train(self, config, workdir):
    return self._given("train")

  def dump(self, dataset, scenes, config, out, checkpoint, tables):
    return self._given("dump")

  def evaluate(self, dataset, camera, dump, scenes, frames, frame_stride, config, out):
    return self._given("evaluate")


def make():
  return Probe()
'''


def _context(tmp_path) -> tuple[stages_lib.Context, dict]:
  (tmp_path / "backend.py").write_text(textwrap.dedent(_BACKEND))
  (tmp_path / "ds" / "scenes" / "scene_0100").mkdir(parents=True)
  ctx = stages_lib.Context(tmp_path / "stages", f"{tmp_path / 'backend.py'}:make")
  return ctx, _stages(stages_lib.DatasetRef(str(tmp_path / "ds"), "digest"))


def test_sweep_stages_ask_for_their_kind(cluster, tmp_path):
  ctx, st = _context(tmp_path)
  e = E.make_engine("ray:accelerator=gpu,accelerator_cpus=2,check=false")
  results = {}
  for wave in (["tables"], ["train"], ["dump", "evaluate"]):
    for r in runner_lib.run_wave(e, ctx, [st[k] for k in wave]):
      results[r["kind"]] = r
  assert results["train"]["assigned"] == results["dump"]["assigned"] == {"CPU": 2.0, "GPU": 1.0}
  assert results["tables"]["assigned"] == results["evaluate"]["assigned"] == {"CPU": 1.0}
  assert results["train"]["omp"] == "2" and results["evaluate"]["omp"] == "1"
  done = json.loads((ctx.stage_dir(st["train"]) / "result.json").read_text())
  assert done["result"]["kind"] == "train"


def test_an_accelerator_stage_on_cpu_jax_fails_in_one_line(cluster, tmp_path):
  ctx, st = _context(tmp_path)
  e = E.make_engine("ray:accelerator=gpu")
  with pytest.raises(E.TaskError) as err:
    runner_lib.run_wave(e, ctx, [st["train"]])
  text = str(err.value)
  assert "\n" not in text
  assert text.startswith(f"train stage {st['train'].key}: asked for 1 GPU but JAX sees only CPU "
                         f"devices; install graspjax[cuda] on the workers"), text
  assert not (ctx.stage_dir(st["train"]) / "result.json").exists()  # the backend never ran
  # CPU stages are not checked
  assert runner_lib.run_wave(e, ctx, [st["evaluate"]])[0]["kind"] == "evaluate"


def _fail_or_sleep(job):
  """Item ``fail`` raises after a moment; the others sleep, then leave a marker."""
  what, folder = job
  if what == "fail":
    time.sleep(0.5)
    raise ValueError("this stage is broken")
  time.sleep(60)
  (Path(folder) / f"{what}.finished").write_text("")
  return what


def test_a_failure_cancels_the_rest_of_the_wave(cluster, tmp_path):
  e = E.RayEngine(retries=0)
  items = [("fail", str(tmp_path))] + [(f"sleep{i}", str(tmp_path)) for i in range(3)]
  names = ["tables stage tables-bad"] + [f"tables stage tables-{i}" for i in range(3)]
  t0 = time.time()
  with pytest.raises(E.TaskError, match=r"^tables stage tables-bad: ValueError: this stage is "
                                        r"broken$"):
    E.run_all(e, _fail_or_sleep, items, names=names)
  assert time.time() - t0 < 30
  deadline = time.time() + 20  # the sleepers are cancelled: the CPUs come back
  while cluster.available_resources().get("CPU", 0) < 2 and time.time() < deadline:
    time.sleep(0.2)
  assert cluster.available_resources().get("CPU", 0) == 2
  assert not list(tmp_path.glob("*.finished"))


def _crash_once(folder):
  """Kills its worker on the first try (a lost worker), returns on the second."""
  mark = Path(folder) / "tried"
  if not mark.exists():
    mark.write_text("")
    os._exit(1)
  return "second try"


def _raise_once(folder):
  mark = Path(folder) / "raised"
  if not mark.exists():
    mark.write_text("")
    raise OSError("flaky")
  return "second try"


def test_retries_follow_the_setting(cluster, tmp_path):
  for name in ("none", "one", "err0", "err1"):
    (tmp_path / name).mkdir()
  with pytest.raises(E.TaskError, match=r"^crash: \w+ after 0 retries"):
    E.run_all(E.RayEngine(retries=0), _crash_once, [str(tmp_path / "none")], names=["crash"])
  # a CPU task's default: one retry of a lost worker
  assert E.run_all(E.RayEngine(), _crash_once, [str(tmp_path / "one")]) == ["second try"]
  with pytest.raises(E.TaskError, match=r"^_raise_once item 0: OSError: flaky$"):
    E.run_all(E.RayEngine(retries=1), _raise_once, [str(tmp_path / "err0")])
  assert E.run_all(E.RayEngine(retries=1, retry_errors=True), _raise_once,
                   [str(tmp_path / "err1")]) == ["second try"]


def _shipped_graspjax(_):
  """The graspjax copies on this worker's path that are not the one imported by default."""
  import sys

  import graspjax

  return graspjax.__file__, [str(Path(p) / m) for p in sys.path for m in ("graspjax", "data_tools")
                            if (Path(p) / m / "__init__.py").is_file()]


def test_package_upload_ships_this_checkout(cluster):
  """Last in the module: it restarts Ray, as ``upload`` needs the engine to start it."""
  here = Path(E.__file__).resolve().parent
  (installed, plain), = E.run_all(E.RayEngine(), _shipped_graspjax, [0])
  with pytest.raises(E.EngineError, match="package=upload ships graspjax with ray.init"):
    E.run_all(E.RayEngine(package="upload"), _shipped_graspjax, [0])
  cluster.shutdown()
  upload = E.RayEngine(package="upload", log_to_driver=False)
  (_, paths), = E.run_all(upload, _shipped_graspjax, [0])
  assert Path(installed).resolve().parent == here  # this venv's (editable) install
  shipped = sorted((Path(p) for p in paths if p not in plain), key=lambda p: p.name)
  assert [p.name for p in shipped] == ["data_tools", "graspjax"], paths  # the copies Ray unpacked
  assert shipped[1].resolve() != here
  assert (shipped[1] / "engines.py").read_text() == (here / "engines.py").read_text()
