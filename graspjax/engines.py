"""Where independent work runs: this process, local worker processes, or a Ray cluster.

One small interface, :class:`Engine`, with ``map(fn, items)``: it calls ``fn(item)`` for
every item and yields ``(index, result)`` pairs as they finish. The sweep's stages, the
per-object and per-scene steps of ``make-dataset`` and the per-scene scoring of
``evaluate`` all go through it, so the same code runs

* ``local`` (``workers=1``): inline, one item after another (the default);
* ``local:N``: N spawned worker processes (``concurrent.futures``, spawn start method:
  JAX and fork do not mix);
* ``ray`` / ``ray:ADDRESS``: one Ray task per item (``ray.init(address)``; without an
  address, ``$RAY_ADDRESS`` or a new local instance). Point it at a cluster with
  ``ray:auto`` on a cluster node or ``ray:ray://HEAD:10001`` from outside.

``fn`` and the items must be picklable for the process and Ray engines (module-level
functions, dataclasses, paths).

**What a Ray task gets.** Every task asks for :class:`Resources` (CPUs, GPUs or another
accelerator resource, memory), given per item to ``map`` (or declared by ``fn`` as a
``resources`` attribute; else one CPU). The sweep's stages declare theirs through a
:class:`Placement`, the engine's setting: tables, noisy copies and evaluations ask for
``cpus`` CPUs; train and dump stages ask for ``accelerators`` of the ``accelerator``
resource (``gpu`` -> Ray's ``num_gpus``, ``tpu`` -> the ``TPU`` resource, any other name
-> that custom resource) plus ``accelerator_cpus`` CPUs. Without ``accelerator=`` every
stage asks for CPUs only. The engine spec carries the setting after the address,
comma-separated::

  --engine ray:auto,accelerator=gpu,accelerator_cpus=8,cpus=2,retries=1

(keys: ``accelerator`` none|gpu|tpu|NAME, ``accelerators``, ``cpus``,
``accelerator_cpus``, ``memory`` (bytes, or with a K/M/G suffix), ``retries``,
``retry_errors``, ``package`` installed|upload, ``log``, ``check``, ``pin``; see
:class:`RayEngine`). In each task the worker

* caps its threads to the CPUs it was given (:meth:`Resources.thread_env`, set through
  the task's ``runtime_env`` so they are in place before anything imports JAX or a BLAS;
  and, for embree, which reads no variable, by pinning the worker: :func:`pinned_cpus`);
* fails in one line when it asked for an accelerator but JAX sees none
  (:func:`check_accelerator`);
* runs ``fn(item)``.

A task that fails cancels the wave's other tasks (queued ones never start, running ones
are interrupted, and killed if still running 5 s later; a resumed sweep redoes them) and
``map`` raises :class:`TaskError`, one line naming the item (the stage) and its cause.
Retries are explicit: by default 0 for a task that holds an accelerator (a training that
died is better resumed from its checkpoint by rerunning the sweep than restarted behind
the user's back) and 1 for a CPU-only task (deterministic, written atomically: a lost
worker costs one rerun); ``retries=N`` sets every task's. They count lost workers and
nodes (Ray's ``max_retries``); an exception raised by ``fn`` is retried only with
``retry_errors`` (Ray's ``retry_exceptions``), since a stage's own error is the same on
every try.

**Code on the workers.** ``package=installed`` (the default) states that every worker's
Python has graspjax installed (a local instance shares this one; on a cluster install
``graspjax[ray,cuda]``, the same version, on every node); ``package=upload`` ships this
checkout's ``graspjax`` and ``data_tools`` as the job's ``runtime_env`` ``py_modules``. The
sweep checks that a worker computes the stage keys it computed (same code), and the
workers' output and warnings reach this terminal (``log_to_driver``, on unless ``log=false``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import fcntl
import multiprocessing
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import jax


class EngineError(ValueError):
  """A bad engine spec, or an engine that cannot start (e.g. Ray not installed)."""


class TaskError(RuntimeError):
  """A Ray task that failed: one line naming the item (e.g. ``train stage train-ab12``)
  and its cause; the worker's exception is chained as ``__cause__`` when Ray has it."""


class AcceleratorMissing(RuntimeError):
  """A task asked for an accelerator and JAX in its worker sees none."""


# ----------------------------------------------------------------------------- resources

ACCELERATORS = {"gpu": "GPU", "tpu": "TPU"}
"""The ``accelerator`` setting's names for Ray's GPU and TPU resources; ``none`` (no
accelerator) and any other name (a custom resource of the cluster) are the others."""

_JAX_PLATFORM = {"GPU": "gpu", "TPU": "tpu"}
_INSTALL_HINT = {"GPU": "install graspjax[cuda] on the workers",
                 "TPU": "install jax[tpu] on the workers"}

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "OPENCV_FOR_THREADS_NUM", "NPROC")
"""The thread-count variables a task's worker gets (see :meth:`Resources.thread_env`)."""


@dataclasses.dataclass(frozen=True)
class Resources:
  """What one task asks the cluster for.

  Attributes:
    cpus: logical CPUs (Ray's ``num_cpus``); the worker's threads are capped to
      ``max(1, floor(cpus))``.
    gpus: GPUs (Ray's ``num_gpus``; a fraction shares a GPU, and caps JAX's memory share).
    accelerator: the name of another accelerator resource (``"TPU"``, or a custom
      resource the cluster declares); '' for none.
    accelerators: how many of ``accelerator`` (with ``accelerator`` only).
    memory: bytes of memory the task reserves (Ray's ``memory``); None: no reservation.
  """

  cpus: float = 1.0
  gpus: float = 0.0
  accelerator: str = ""
  accelerators: float = 0.0
  memory: int | None = None

  def __post_init__(self):
    for name in ("cpus", "gpus", "accelerators"):
      if getattr(self, name) < 0:
        raise EngineError(f"resources: {name} must be >= 0, got {getattr(self, name)}")
    if bool(self.accelerator) != (self.accelerators > 0):
      raise EngineError(f"resources: accelerator {self.accelerator!r} and accelerators "
                        f"{self.accelerators} go together (a name and a count > 0, or neither)")
    if self.accelerator in ("GPU", "CPU", "memory"):
      raise EngineError(f"resources: accelerator {self.accelerator!r} is Ray's own resource: "
                        f"use gpus= / cpus= / memory=")
    if self.gpus and self.accelerator:
      raise EngineError("resources: ask for gpus or another accelerator, not both")
    if self.memory is not None and self.memory <= 0:
      raise EngineError(f"resources: memory must be > 0 bytes, got {self.memory}")

  @property
  def threads(self) -> int:
    """The threads the worker may run: ``floor(cpus)``, at least 1."""
    return max(1, int(self.cpus))

  def wants(self) -> tuple[str, float] | None:
    """``("GPU", gpus)``, ``(accelerator, accelerators)`` or None (CPUs only)."""
    if self.gpus > 0:
      return "GPU", self.gpus
    if self.accelerator:
      return self.accelerator, self.accelerators
    return None

  def ray_options(self) -> dict:
    """The resource part of ``ray.remote(...).options(...)``."""
    out: dict[str, Any] = {"num_cpus": self.cpus, "num_gpus": self.gpus}
    if self.accelerator:
      out["resources"] = {self.accelerator: self.accelerators}
    if self.memory is not None:
      out["memory"] = int(self.memory)
    return out

  def thread_env(self) -> dict[str, str]:
    """Environment variables that cap a worker's threads to :attr:`threads` (N).

    * ``NPROC=N``: XLA's CPU client sizes its intra-op thread pool from it (else from
      every core the process may use; with JAX 0.10 a small jit on 2 cores starts 15
      threads with ``NPROC=1``, 17 without, 29 with ``NPROC=8``).
    * For N = 1, ``XLA_FLAGS`` += ``--xla_cpu_multi_thread_eigen=false``: XLA's CPU
      matmuls and convolutions then run in the calling thread instead of Eigen's pool.
      ``${XLA_FLAGS}`` keeps the worker's own flags in front (Ray expands it). The
      often quoted ``intra_op_parallelism_threads=N`` is TensorFlow's, not XLA's: in
      ``XLA_FLAGS`` alone XLA reads it as a file name and aborts, so it is not set.
    * ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS``,
      ``NUMEXPR_NUM_THREADS``: numpy's and scipy's BLAS and LAPACK, OpenMP code (and
      torch, in the comparator benchmarks).
    * ``OPENCV_FOR_THREADS_NUM``: OpenCV's parallel loops (image resizing, filters).
    * Without an accelerator, ``JAX_PLATFORMS=cpu``: Ray hides the node's GPUs from such a
      task, so JAX would otherwise try and fail to start CUDA first.
    * With a fractional GPU, ``XLA_PYTHON_CLIENT_MEM_FRACTION`` = 0.75 x the fraction, so
      the tasks sharing a GPU do not each preallocate 75 % of it.

    Embree (trimesh's ray caster in the dataset renderer) runs on TBB, which reads no
    variable and ``embreex`` takes no device config: it sizes its pool from the CPU
    affinity mask, which :func:`pinned_cpus` sets.
    """
    n = self.threads
    env = {name: str(n) for name in THREAD_VARIABLES}
    if n == 1:
      env["XLA_FLAGS"] = "${XLA_FLAGS} --xla_cpu_multi_thread_eigen=false"
    if self.wants() is None:
      env["JAX_PLATFORMS"] = "cpu"
    if 0 < self.gpus < 1:
      env["XLA_PYTHON_CLIENT_MEM_FRACTION"] = f"{0.75 * self.gpus:.3f}"
    return env


def parse_bytes(text: str, where: str = "memory") -> int:
  """``"8G"`` -> 8 * 2**30; ``"512M"``, ``"64K"`` or a plain number of bytes."""
  scale = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
  t = text.strip().upper().removesuffix("B")
  try:
    if t and t[-1] in scale:
      return int(float(t[:-1]) * scale[t[-1]])
    return int(t)
  except ValueError:
    raise EngineError(f"{where}={text!r}: expected bytes, e.g. 8G, 512M or 1000000") from None


@dataclasses.dataclass(frozen=True)
class Placement:
  """The engine's setting: what a CPU task and an accelerated task ask for.

  Attributes:
    accelerator: ``none`` (every task asks for CPUs only), ``gpu``, ``tpu`` or the name of
      a custom resource the cluster declares (``ray start --resources='{"A": 4}'``).
    accelerators: how many an accelerated task asks for (a GPU fraction shares one).
    cpus: CPUs of a CPU task (tables, noisy copies, evaluations, dataset objects).
    accelerator_cpus: CPUs of an accelerated task (its data loading, the search on the
      host); raise it on a GPU node with many cores per GPU.
    memory: bytes each task reserves (None: none).
  """

  accelerator: str = "none"
  accelerators: float = 1.0
  cpus: float = 1.0
  accelerator_cpus: float = 1.0
  memory: int | None = None

  def __post_init__(self):
    if not self.accelerator:
      raise EngineError("placement: accelerator must be none, gpu, tpu or a resource name")
    if self.accelerators <= 0 or self.cpus <= 0 or self.accelerator_cpus <= 0:
      raise EngineError(f"placement: accelerators ({self.accelerators}), cpus ({self.cpus}) and "
                        f"accelerator_cpus ({self.accelerator_cpus}) must be > 0")
    self.accelerated()  # validates the resource name

  def cpu(self) -> Resources:
    """A CPU task's resources."""
    return Resources(cpus=self.cpus, memory=self.memory)

  def accelerated(self) -> Resources:
    """An accelerated task's resources (a CPU task's when ``accelerator`` is none)."""
    if self.accelerator == "none":
      return self.cpu()
    name = ACCELERATORS.get(self.accelerator.lower(), self.accelerator)
    if name == "GPU":
      return Resources(cpus=self.accelerator_cpus, gpus=self.accelerators, memory=self.memory)
    return Resources(cpus=self.accelerator_cpus, accelerator=name, accelerators=self.accelerators,
                     memory=self.memory)


# ----------------------------------------------------------------------------- in the worker


def check_accelerator(resources: Resources, name: str) -> None:
  """Raise :class:`AcceleratorMissing` (one line) when ``resources`` asks for an
  accelerator and JAX in this process sees none of that kind (GPU -> a ``gpu`` device,
  TPU -> ``tpu``, another resource -> any device but a CPU)."""
  want = resources.wants()
  if want is None:
    return
  kind, count = want
  try:
    platforms = sorted({d.platform for d in jax.devices()})
    seen = ", ".join(p.upper() for p in platforms)
  except RuntimeError as e:  # e.g. JAX_PLATFORMS names a backend that cannot start
    platforms, seen = [], f"no usable backend ({str(e).splitlines()[0]})"
  platform = _JAX_PLATFORM.get(kind)
  ok = platform in platforms if platform else any(p != "cpu" for p in platforms)
  if ok:
    return
  forced = os.environ.get("JAX_PLATFORMS")
  hint = _INSTALL_HINT.get(kind, f"give the workers a JAX backend for the {kind} resource")
  raise AcceleratorMissing(
    f"{name}: asked for {count:g} {kind} but JAX sees only {seen} devices; {hint}"
    + (f" (and unset JAX_PLATFORMS={forced})" if forced else ""))


@contextlib.contextmanager
def pinned_cpus(n: int, lock_dir: str | os.PathLike | None = None) -> Iterator[set[int] | None]:
  """Pin every thread of this process to ``n`` CPUs no other pinned task on this node holds.

  A CPU is held through an exclusive ``flock`` on ``LOCK_DIR/<cpu>.lock`` (default: a
  ``graspjax-cpus`` folder in the system's temp directory, shared by the node's workers;
  a dead worker's locks go with it). Threads started inside inherit the mask, and TBB
  (embree) and XLA's CPU client size their pools from it. Yields the CPUs, or None (no
  pinning) when ``n`` covers every allowed CPU or fewer than ``n`` are free (a node whose
  Ray CPUs outnumber its cores); the previous mask comes back on exit.
  """
  allowed = sorted(os.sched_getaffinity(0))
  if n >= len(allowed):
    yield None
    return
  folder = Path(lock_dir) if lock_dir is not None else Path(tempfile.gettempdir()) / "graspjax-cpus"
  folder.mkdir(parents=True, exist_ok=True)
  start = os.getpid() % len(allowed)  # spread the first tries over the cores
  with contextlib.ExitStack() as locks:  # closing a lock file releases its lock
    cpus: set[int] = set()
    for cpu in allowed[start:] + allowed[:start]:
      f = locks.enter_context(open(folder / f"{cpu}.lock", "w"))
      try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
      except OSError:
        continue
      cpus.add(cpu)
      if len(cpus) == n:
        break
    if len(cpus) < n:
      yield None
      return
    _set_affinity(cpus)
    try:
      yield cpus
    finally:
      _set_affinity(set(allowed))


def _set_affinity(cpus: set[int]) -> None:
  """``sched_setaffinity`` for every thread of this process (it is per thread on Linux)."""
  for tid in os.listdir("/proc/self/task"):
    with contextlib.suppress(OSError):  # a thread that ended meanwhile
      os.sched_setaffinity(int(tid), cpus)


@dataclasses.dataclass(frozen=True)
class _Task:
  """What the worker wrapper needs besides ``fn`` and the item."""

  name: str
  resources: Resources
  check: bool
  pin: bool


def _run_task(fn: Callable[[Any], Any], item: Any, task: _Task) -> Any:
  """A Ray task's body: pin, check the accelerator, run ``fn(item)``."""
  with pinned_cpus(task.resources.threads) if task.pin else contextlib.nullcontext():
    if task.check:
      check_accelerator(task.resources, task.name)
    return fn(item)


# ----------------------------------------------------------------------------- engines


class Engine(Protocol):
  """Runs ``fn(item)`` for every item; yields ``(index, result)`` in completion order.

  ``resources`` (one :class:`Resources` or one per item), ``retries`` (one int or one per
  item) and ``names`` (per item, for errors) are for engines that place work; the local
  engine accepts and ignores them."""

  workers: int

  def map(self, fn: Callable[[Any], Any], items: Sequence[Any], resources=None, retries=None,
          names: Sequence[str] | None = None) -> Iterator[tuple[int, Any]]: ...


class LocalEngine:
  """``workers == 1``: inline in this process; else a pool of spawned processes."""

  placement = Placement()

  def __init__(self, workers: int = 1):
    if workers < 1:
      raise EngineError(f"local engine: workers must be >= 1, got {workers}")
    self.workers = int(workers)

  def map(self, fn, items, resources=None, retries=None, names=None):
    items = list(items)
    if self.workers == 1 or len(items) <= 1:
      for i, item in enumerate(items):
        yield i, fn(item)
      return
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=min(self.workers, len(items)), mp_context=ctx) as ex:
      futures = {ex.submit(fn, item): i for i, item in enumerate(items)}
      try:
        for fut in cf.as_completed(futures):
          yield futures[fut], fut.result()
      except BaseException:
        for fut in futures:
          fut.cancel()
        raise

  def __repr__(self) -> str:
    return f"local:{self.workers}"


def _per_item(value, n: int, what: str) -> list:
  if isinstance(value, (list, tuple)):
    if len(value) != n:
      raise EngineError(f"{what}: {len(value)} given for {n} items")
    return list(value)
  return [value] * n


PACKAGES = ("installed", "upload")


class RayEngine:
  """One Ray task per item on the cluster at ``address`` (see the module docstring).

  Args:
    address: ``ray.init``'s address (None: ``$RAY_ADDRESS`` or a new local instance); an
      already initialised Ray is used as it is.
    placement: what CPU and accelerated tasks ask for (:class:`Placement`).
    retries: every task's retries (None: 0 with an accelerator, 1 without).
    retry_errors: also retry exceptions raised by ``fn`` (not only lost workers).
    package: how graspjax reaches the workers. ``installed`` (default): the workers import
      the graspjax installed in their Python (on a local instance, this one; on a cluster,
      ``pip install 'graspjax[ray,cuda]'`` on every node, the same version as here).
      ``upload``: ship this checkout's ``graspjax`` (and ``data_tools`` beside it) as the
      job's ``runtime_env`` ``py_modules`` when the engine starts Ray (Ray uploads local
      folders only for a whole job); their dependencies must still be installed. The copy
      goes on the workers' ``PYTHONPATH``, ahead of a regular install but behind an
      editable one (whose import hook comes first).
    log_to_driver: show the workers' output and warnings here (when this engine starts Ray).
    check: fail a task that asked for an accelerator when JAX sees none
      (:func:`check_accelerator`); off only for backends that do not run JAX.
    pin: pin each task to its CPUs (:func:`pinned_cpus`), the cap of embree's threads.
  """

  CANCEL_GRACE_S = 5.0
  """Seconds a cancelled task has to stop before it is killed (:meth:`_cancel`)."""

  def __init__(self, address: str | None = None, placement: Placement | None = None,
               retries: int | None = None, retry_errors: bool = False, package: str = "installed",
               log_to_driver: bool = True, check: bool = True, pin: bool = True):
    if package not in PACKAGES:
      raise EngineError(f"ray engine: package={package!r}: expected one of {list(PACKAGES)}")
    if retries is not None and retries < 0:
      raise EngineError(f"ray engine: retries must be >= 0, got {retries}")
    self.address = address or os.environ.get("RAY_ADDRESS") or None
    self.placement = placement or Placement()
    self.retries = retries
    self.retry_errors = bool(retry_errors)
    self.package = package
    self.log_to_driver = bool(log_to_driver)
    self.check = bool(check)
    self.pin = bool(pin)
    self.workers = 0  # decided by the cluster

  def _ray(self):
    try:
      import ray  # noqa: PLC0415  optional: pip install 'graspjax[ray]'
    except ImportError as e:
      raise EngineError("the ray engine needs Ray: pip install 'graspjax[ray]'") from e
    if not ray.is_initialized():
      job = {"py_modules": self.py_modules()} if self.package == "upload" else None
      ray.init(address=self.address, log_to_driver=self.log_to_driver, runtime_env=job)
    elif self.package == "upload" and not ray.get_runtime_context().runtime_env.get("py_modules"):
      raise EngineError("ray engine: package=upload ships graspjax with ray.init (Ray takes local "
                        "folders only for a whole job), but Ray is already initialised without "
                        f"py_modules: let the engine start Ray, or pass runtime_env="
                        f"{{'py_modules': {self.py_modules()}}} to your ray.init")
    return ray

  @staticmethod
  def py_modules() -> list[str]:
    """The folders ``package=upload`` ships: this ``graspjax`` and the ``data_tools``
    beside it (the dataset builder's per-object work), when there is one."""
    here = Path(__file__).resolve().parent
    return [str(p) for p in [here, here.parent / "data_tools"]
            if p == here or (p / "__init__.py").is_file()]

  def default_retries(self, resources: Resources) -> int:
    """``retries`` when set; else 0 for a task holding an accelerator, 1 for a CPU task."""
    if self.retries is not None:
      return self.retries
    return 0 if resources.wants() is not None else 1

  def runtime_env(self, resources: Resources) -> dict:
    """A task's ``runtime_env``: its thread caps (Ray merges them into the job's, which
    holds the package with ``upload``)."""
    return {"env_vars": resources.thread_env()}

  def options(self, resources: Resources, retries: int) -> dict:
    """Everything a task's ``.options(...)`` gets."""
    return {**resources.ray_options(), "max_retries": int(retries),
            "retry_exceptions": self.retry_errors, "runtime_env": self.runtime_env(resources)}

  def map(self, fn, items, resources=None, retries=None, names=None):
    """Submit one task per item, yield ``(index, result)`` as they finish; on the first
    failure cancel the rest and raise :class:`TaskError`.

    Args:
      fn: a picklable callable of one item.
      items: the items.
      resources: one :class:`Resources` or one per item (None: ``fn.resources`` if ``fn``
        declares it, else the placement's CPU task).
      retries: one count or one per item (None: :meth:`default_retries`).
      names: each item's name in errors (default ``"<fn name> item <index>"``).
    """
    items = list(items)
    if not items:
      return
    n = len(items)
    if resources is None:
      resources = getattr(fn, "resources", None) or self.placement.cpu()
    res = _per_item(resources, n, "resources")
    tries = [self.default_retries(r) if t is None else t
             for r, t in zip(res, _per_item(retries, n, "retries"))]
    label = getattr(fn, "__name__", "task")
    names = list(names) if names is not None else [f"{label} item {i}" for i in range(n)]
    if len(names) != n:
      raise EngineError(f"names: {len(names)} given for {n} items")
    ray = self._ray()
    task = ray.remote(_run_task)
    fn_ref = ray.put(fn)
    refs = {}
    for i, item in enumerate(items):
      spec = _Task(names[i], res[i], self.check, self.pin)
      refs[task.options(**self.options(res[i], tries[i])).remote(fn_ref, item, spec)] = i
    pending = list(refs)
    try:
      while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
          i = refs[ref]
          try:
            value = ray.get(ref)
          except Exception as e:  # noqa: BLE001  (Ray's task errors; re-raised as one line)
            raise _task_error(e, names[i], tries[i]) from getattr(e, "cause", None) or e
          yield i, value
    finally:
      if pending:  # after a failure, or when the caller stops early
        self._cancel(ray, pending)

  def _cancel(self, ray, refs: list) -> None:
    """Cancel ``refs``: queued tasks never start, running ones get a ``KeyboardInterrupt``;
    a task still running ``CANCEL_GRACE_S`` later (one caught between queued and running,
    or one that does not return to Python) is killed with its worker (``force``)."""
    for ref in refs:
      ray.cancel(ref)
    _, stuck = ray.wait(refs, num_returns=len(refs), timeout=self.CANCEL_GRACE_S)
    for ref in stuck:
      ray.cancel(ref, force=True)

  def __repr__(self) -> str:
    accelerator = self.placement.accelerator
    return f"ray:{self.address or 'local'}" + (f",accelerator={accelerator}"
                                               if accelerator != "none" else "")


def _task_error(e: Exception, name: str, retries: int) -> TaskError:
  """One line for a failed task: the worker's own exception, or what happened to it."""
  cause = getattr(e, "cause", None)
  if isinstance(cause, AcceleratorMissing):
    return TaskError(str(cause))
  if isinstance(cause, BaseException):
    text = str(cause).strip().splitlines()
    hint = ""
    if isinstance(cause, ModuleNotFoundError):
      hint = " (install graspjax on the workers, or use the ray engine's package=upload)"
    return TaskError(f"{name}: {type(cause).__name__}: {text[0] if text else ''}{hint}")
  text = str(e).strip().splitlines()
  return TaskError(f"{name}: {type(e).__name__} after {retries} retries: {text[0] if text else ''}")


# ----------------------------------------------------------------------------- specs

_BOOLS = {"1": True, "true": True, "yes": True, "on": True,
          "0": False, "false": False, "no": False, "off": False}


def _ray_engine(spec: str, arg: str) -> RayEngine:
  """``ray[:ADDRESS][,KEY=VALUE...]`` (see the module docstring for the keys)."""
  address, opts = None, {}
  for part in (p.strip() for p in arg.split(",") if p.strip()):
    key, eq, value = part.partition("=")
    if not eq:
      if address is not None:
        raise EngineError(f"engine {spec!r}: two addresses ({address!r}, {part!r})")
      address = part
    elif key in opts:
      raise EngineError(f"engine {spec!r}: {key} given twice")
    else:
      opts[key.strip()] = value.strip()
  placement_keys = {"accelerator": str, "accelerators": float, "cpus": float,
                    "accelerator_cpus": float, "memory": parse_bytes}
  engine_keys = {"retries": int, "retry_errors": bool, "package": str, "log": bool, "check": bool,
                 "pin": bool}
  placement, engine = {}, {}
  for key, value in opts.items():
    kind = placement_keys.get(key) or engine_keys.get(key)
    if kind is None:
      raise EngineError(f"engine {spec!r}: unknown setting {key!r}; expected one of "
                        f"{sorted(placement_keys) + sorted(engine_keys)}")
    try:
      if kind is bool:
        parsed = _BOOLS[value.lower()]
      elif kind is parse_bytes:
        parsed = parse_bytes(value, key)
      else:
        parsed = kind(value)
    except EngineError as e:
      raise EngineError(f"engine {spec!r}: {e}") from None
    except (KeyError, ValueError):
      raise EngineError(f"engine {spec!r}: {key}={value!r}: expected "
                        f"{'true/false' if kind is bool else kind.__name__}") from None
    (placement if key in placement_keys else engine)[key] = parsed
  if "log" in engine:
    engine["log_to_driver"] = engine.pop("log")
  return RayEngine(address, Placement(**placement), **engine)


def make_engine(spec: str | Engine | None = "local", workers: int | None = None) -> Engine:
  """``local``, ``local:N``, ``ray``, ``ray:ADDRESS`` (or an engine, returned as is).

  A Ray spec may carry settings after the address: ``ray:auto,accelerator=gpu,cpus=2``
  (``ray:accelerator=gpu`` without one; see the module docstring). ``workers`` (when
  given) sets N of a plain ``local`` spec.
  """
  if spec is None:
    spec = "local"
  if not isinstance(spec, str):
    return spec
  kind, _, arg = spec.partition(":")
  if kind.startswith("ray,"):
    kind, arg = "ray", kind[len("ray,"):] + (f":{arg}" if arg else "")
  if kind == "local":
    try:
      n = int(arg) if arg else (workers or 1)
    except ValueError:
      raise EngineError(f"engine {spec!r}: expected local:N with N a whole number") from None
    return LocalEngine(n)
  if kind == "ray":
    return _ray_engine(spec, arg)
  raise EngineError(f"engine {spec!r}: expected local, local:N, ray or ray:ADDRESS"
                    f"[,accelerator=gpu,...]")


def run_all(engine: Engine, fn: Callable[[Any], Any], items: Sequence[Any], bar=None,
            **placement) -> list:
  """``[fn(item) for item in items]`` through ``engine``, in item order; ``bar.update(1)``
  per finished item when a tqdm bar is given. ``placement`` (``resources``, ``retries``,
  ``names``) goes to ``engine.map``."""
  items = list(items)
  out: list = [None] * len(items)
  for i, result in engine.map(fn, items, **placement):
    out[i] = result
    if bar is not None:
      bar.update(1)
  return out
