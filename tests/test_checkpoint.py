"""graspjax.training.checkpoint: round trips, async saves, damaged checkpoints and the
fallback to the newest intact one, partial restores, epath paths, SIGKILL, a full disk."""

from __future__ import annotations

import gc
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path
from typing import Any

import flax.struct
import grain
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from etils import epath

from graspjax.training import checkpoint as ckpt_lib
from graspjax.training.checkpoint import Checkpointer, CheckpointError, abstract_with_sharding

ROOT = Path(__file__).resolve().parents[1]
LOGGER = "graspjax.training.checkpoint"


@flax.struct.dataclass
class State:
  step: Any
  params: Any
  opt_state: Any
  batch_stats: Any


def _state(value: float) -> State:
  """A small train state whose every array depends on ``value``; the kernel is sharded
  over the 8 fake devices (one chunk file per shard), the rest replicated."""
  mesh = jax.make_mesh((8,), ("data",))
  rows = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
  replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
  params = {
    "dense": {"kernel": jax.device_put(jnp.arange(64.0).reshape(16, 4) + value, rows),
              "bias": jax.device_put(jnp.full((4,), value), replicated)},
  }
  opt_state = optax.adam(1e-3).init(params)
  opt_state = jax.tree.map(lambda x: x + value if x.dtype == jnp.float32 else x, opt_state)
  return State(step=jax.device_put(jnp.asarray(int(value), jnp.int32), replicated), params=params,
               opt_state=opt_state,
               batch_stats={"bn": {"mean": jax.device_put(jnp.full((4,), -value), replicated)}})


def _abstract(tree):
  return abstract_with_sharding(tree, jax.tree.map(lambda x: x.sharding, tree))


def _assert_same(restored, expected):
  assert jax.tree.structure(restored) == jax.tree.structure(expected)
  for r, e in zip(jax.tree.leaves(restored), jax.tree.leaves(expected)):
    assert r.shape == e.shape and r.dtype == e.dtype
    np.testing.assert_array_equal(np.asarray(r), np.asarray(e))
    assert r.sharding.is_equivalent_to(e.sharding, r.ndim)


def _saved_run(tmp_path, steps=(1, 2, 3), **kwargs):
  """``tmp_path/run/checkpoints`` with one checkpoint per step; returns (folder, states)."""
  folder = tmp_path / "run" / "checkpoints"
  states = {s: _state(float(s)) for s in steps}
  with Checkpointer(folder, **kwargs) as ckpt:
    for s in steps:
      ckpt.save(s, states[s])
  return folder, states


def _kernel_chunk(folder: Path, step: int) -> Path:
  chunks = sorted(p for p in (folder / str(step) / "state" / "params.dense.kernel").iterdir()
                  if not p.name.startswith("."))
  assert len(chunks) == 8  # one per shard
  return chunks[3]


def _truncate(path: Path):
  path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_one_byte(path: Path):
  data = bytearray(path.read_bytes())
  data[len(data) // 2] ^= 0x01
  path.write_bytes(bytes(data))


def _damage(folder: Path, step: int, kind: str) -> tuple[str, str]:
  """Damage checkpoint ``step``; returns (the file the message must name, its problem)."""
  if kind in ("truncated", "deleted", "corrupted"):
    chunk = _kernel_chunk(folder, step)
    {"truncated": _truncate, "deleted": Path.unlink, "corrupted": _flip_one_byte}[kind](chunk)
    problem = {"truncated": "truncated", "deleted": "missing", "corrupted": "corrupted"}[kind]
    return chunk.relative_to(folder / str(step)).as_posix(), problem
  if kind == "empty folder":
    shutil.rmtree(folder / str(step))
    (folder / str(step)).mkdir()
    return f"{step}/", "empty"
  if kind == "no metadata":
    (folder / str(step) / "state" / "_METADATA").unlink()
    return "state/_METADATA", "missing"
  raise AssertionError(kind)


def _one_line(message: str):
  assert "\n" not in message and "Traceback" not in message, message
  assert len(message) < 600, message


# ------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("async_save", [True, False])
def test_round_trip_restores_every_leaf_with_its_sharding(tmp_path, async_save):
  folder, states = _saved_run(tmp_path, async_save=async_save)
  with Checkpointer(folder) as ckpt:
    assert ckpt.all_steps() == [1, 2, 3]
    assert ckpt.latest_step() == 3
    _assert_same(ckpt.restore(None, _abstract(states[3])), states[3])
    _assert_same(ckpt.restore(2, _abstract(states[1])), states[2])
  assert sorted(p.name for p in folder.iterdir()) == ["1", "2", "3"]  # no temporary folders
  assert (folder / "3" / ckpt_lib.DIGESTS_NAME).is_file()


def test_async_save_returns_before_the_write_and_the_next_save_waits(tmp_path):
  folder = tmp_path / "run" / "checkpoints"
  big = {"w": jnp.arange(2_000_000, dtype=jnp.float32)}
  ckpt = Checkpointer(folder, max_to_keep=5)
  ckpt.save(1, big)
  ckpt.save(2, {"w": big["w"] + 1})  # waits for step 1 first
  assert 1 in ckpt.all_steps()
  ckpt.close()
  with Checkpointer(folder) as again:
    assert again.all_steps() == [1, 2]
    restored = again.restore(2, _abstract(big))
  np.testing.assert_array_equal(np.asarray(restored["w"]), np.asarray(big["w"] + 1))


def test_data_iterator_state_round_trip(tmp_path):
  folder = tmp_path / "run" / "checkpoints"
  iterator = iter(grain.MapDataset.range(20).to_iter_dataset())
  assert [next(iterator) for _ in range(3)] == [0, 1, 2]
  state = _state(1.0)
  with Checkpointer(folder) as ckpt:
    ckpt.save(3, state, iterator)
  assert [next(iterator) for _ in range(4)] == [3, 4, 5, 6]
  with Checkpointer(folder) as ckpt:
    step, restored = ckpt.restore_latest_intact(_abstract(state), iterator)
  assert step == 3
  _assert_same(restored, state)
  assert next(iterator) == 3


def test_restore_needs_no_folder_and_creates_none(tmp_path):
  folder = tmp_path / "nothing" / "checkpoints"
  with Checkpointer(folder) as ckpt:
    assert ckpt.latest_step() is None and ckpt.all_steps() == []
    assert ckpt.restore_latest_intact(_abstract(_state(0.0))) == (None, None)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
      ckpt.restore(None, _abstract(_state(0.0)))
  assert not (tmp_path / "nothing").exists()


def test_an_older_orbax_checkpoint_without_digests_still_restores(tmp_path):
  """Checkpoints written before this module kept digests (OCDBT, StandardSave)."""
  import orbax.checkpoint as ocp

  folder = tmp_path / "run" / "checkpoints"
  state = _state(4.0)
  options = ocp.CheckpointManagerOptions(create=True, enable_async_checkpointing=False)
  with ocp.CheckpointManager(folder, options=options) as manager:
    manager.save(4, args=ocp.args.Composite(state=ocp.args.StandardSave(state)))
  with Checkpointer(folder) as ckpt:
    _assert_same(ckpt.restore(4, _abstract(state)), state)
    variables = ckpt.restore_params(4, {"params": _abstract(state.params)})
  _assert_same(variables["params"], state.params)


# ------------------------------------------------------------------------- damage


DAMAGE = ["truncated", "deleted", "corrupted", "empty folder", "no metadata"]


@pytest.mark.parametrize("kind", DAMAGE)
def test_damaged_newest_checkpoint_is_refused_and_resume_falls_back(tmp_path, caplog, kind):
  folder, states = _saved_run(tmp_path)
  file, problem = _damage(folder, 3, kind)
  run = str(tmp_path / "run")
  with Checkpointer(folder) as ckpt:
    with pytest.raises(CheckpointError) as info:
      ckpt.restore(3, _abstract(states[3]))
    message = str(info.value)
    _one_line(message)
    assert f"checkpoint 3 of {run} is damaged ({file}: " in message and problem in message
    assert info.value.damaged and info.value.step == 3 and info.value.file == file
    with caplog.at_level(logging.WARNING, logger=LOGGER):
      step, restored = ckpt.restore_latest_intact(_abstract(states[3]))
  assert step == 2
  _assert_same(restored, states[2])
  lines = [r.getMessage() for r in caplog.records if r.name == LOGGER]
  assert len(lines) == 1, lines
  assert lines[0].startswith(f"checkpoint 3 of {run} is damaged ({file}: ")
  assert lines[0].endswith("; resuming from 2") and problem in lines[0]


def test_resumed_run_overwrites_the_damaged_step_it_skipped(tmp_path):
  folder, _ = _saved_run(tmp_path)
  _damage(folder, 3, "truncated")
  new = _state(30.0)
  with Checkpointer(folder) as ckpt:
    assert ckpt.restore_latest_intact(_abstract(new))[0] == 2
    ckpt.save(3, new)
  with Checkpointer(folder) as ckpt:
    assert ckpt.restore_latest_intact(_abstract(new))[0] == 3
    _assert_same(ckpt.restore(3, _abstract(new)), new)


def test_every_checkpoint_damaged_is_one_line_naming_run_steps_and_files(tmp_path, caplog):
  folder, states = _saved_run(tmp_path, steps=(1, 2))
  file2, _ = _damage(folder, 2, "corrupted")
  file1, _ = _damage(folder, 1, "deleted")
  with (Checkpointer(folder) as ckpt, caplog.at_level(logging.WARNING, logger=LOGGER),
        pytest.raises(CheckpointError) as info):
    ckpt.restore_latest_intact(_abstract(states[2]))
  message = str(info.value)
  _one_line(message)
  assert f"every checkpoint of {tmp_path / 'run'} is damaged" in message
  assert f"checkpoint 2: {file2}: corrupted" in message
  assert f"checkpoint 1: {file1}: missing" in message
  assert not [r for r in caplog.records if r.name == LOGGER]  # nothing was resumed


def test_missing_metadata_is_skipped_by_latest_step_and_refused_by_name(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1, 2))
  _damage(folder, 2, "no metadata")
  with Checkpointer(folder) as ckpt:
    assert ckpt.all_steps() == [1, 2] and ckpt.latest_step() == 1
    with pytest.raises(CheckpointError, match=r"checkpoint 2 of .* \(state/_METADATA: missing"):
      ckpt.restore_params(2, {"params": _abstract(states[2].params)})


def test_a_state_of_another_model_is_a_mismatch_not_damage(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1,))
  other = states[1].replace(params={"dense": {"kernel": jnp.zeros((3, 3)), "bias": jnp.zeros(4)}})
  with Checkpointer(folder) as ckpt, pytest.raises(CheckpointError, match="does not match") as info:
    ckpt.restore_latest_intact(_abstract(other))
  _one_line(str(info.value))
  assert not info.value.damaged


def test_a_partial_temporary_folder_is_ignored(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1, 2))
  partial = folder / "3.orbax-checkpoint-tmp" / "state" / "params.dense.kernel"
  partial.mkdir(parents=True)
  (partial / "0.0").write_bytes(b"\x00" * 7)
  with Checkpointer(folder) as ckpt:
    assert ckpt.all_steps() == [1, 2] and ckpt.latest_step() == 2
    assert ckpt.restore_latest_intact(_abstract(states[2]))[0] == 2
    ckpt.save(3, states[2])  # the step's stale temporary folder does not block its save
  with Checkpointer(folder) as ckpt:
    _assert_same(ckpt.restore(3, _abstract(states[2])), states[2])


# ------------------------------------------------------------------------- partial restores


def test_restore_params_never_opens_the_optimizer_files(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1, 2))
  for p in (folder / "2" / "state").iterdir():
    if p.name.startswith("opt_state."):
      shutil.rmtree(p)
  wanted = {"params": _abstract(states[2].params), "batch_stats": _abstract(states[2].batch_stats)}
  with Checkpointer(folder) as ckpt:
    variables = ckpt.restore_params(2, wanted)
    assert sorted(variables) == ["batch_stats", "params"]
    _assert_same(variables["params"], states[2].params)
    _assert_same(variables["batch_stats"], states[2].batch_stats)
    missing = r"checkpoint 2 of .*\(state/opt_state\.[^ ]*: missing"
    with pytest.raises(CheckpointError, match=missing):
      ckpt.restore(2, _abstract(states[2]))  # the full state does need them
  on_device = ckpt_lib.restore_on_first_device(folder, {"params": states[2].params}, step=2)
  assert list(on_device) == ["params"]
  kernel = on_device["params"]["dense"]["kernel"]
  assert kernel.devices() == {jax.local_devices()[0]}
  np.testing.assert_array_equal(np.asarray(kernel), np.asarray(states[2].params["dense"]["kernel"]))


def test_restore_params_of_a_model_without_batch_statistics(tmp_path):
  state = _state(5.0).replace(batch_stats={})
  with Checkpointer(tmp_path / "run" / "checkpoints") as ckpt:
    ckpt.save(5, state)
    variables = ckpt.restore_params(None, {"params": _abstract(state.params), "batch_stats": {}})
  assert variables["batch_stats"] == {}
  _assert_same(variables["params"], state.params)


def test_restore_params_names_a_subtree_the_checkpoint_lacks(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1,))
  with Checkpointer(folder) as ckpt, pytest.raises(CheckpointError, match="has no ema_") as info:
    ckpt.restore_params(1, {"ema_params": _abstract(states[1].params)})
  _one_line(str(info.value))


def test_restore_on_first_device_of_the_whole_state(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1, 2))
  restored = ckpt_lib.restore_on_first_device(folder, jax.eval_shape(lambda: states[1]))
  assert isinstance(restored, State) and int(restored.step) == 2
  for leaf in jax.tree.leaves(restored):
    assert leaf.devices() == {jax.local_devices()[0]}
  np.testing.assert_array_equal(np.asarray(restored.opt_state[0].mu["dense"]["kernel"]),
                                np.asarray(states[2].opt_state[0].mu["dense"]["kernel"]))


# ------------------------------------------------------------------------- paths


@pytest.mark.parametrize("url", ["gs://bucket/run", "s3://bucket/a/run", "gs://b/run/checkpoints"])
def test_url_like_directories_stay_urls(url):
  path = ckpt_lib.checkpoint_path(url)
  assert isinstance(path, epath.Path)
  assert str(path) == url and os.fspath(path) == url
  assert str(ckpt_lib.checkpoint_path(epath.Path(url))) == url


def test_local_directories_become_absolute_and_run_names_the_workdir(tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)
  assert str(ckpt_lib.checkpoint_path("run/checkpoints")) == str(tmp_path / "run" / "checkpoints")
  run = ckpt_lib.run_folder(ckpt_lib.checkpoint_path("gs://b/run/checkpoints"))
  assert str(run) == "gs://b/run"
  assert str(ckpt_lib.run_folder(ckpt_lib.checkpoint_path("gs://b/other"))) == "gs://b/other"


def test_str_and_epath_directories_name_the_same_checkpoints(tmp_path):
  folder, states = _saved_run(tmp_path, steps=(1,))
  for directory in (str(folder), epath.Path(folder), folder):
    with Checkpointer(directory) as ckpt:
      assert str(ckpt.directory) == str(folder) and ckpt.run == str(tmp_path / "run")
      _assert_same(ckpt.restore(1, _abstract(states[1])), states[1])


# ------------------------------------------------------------------------- processes


def _python(script: str, *args, timeout=240, prefix=()):
  env = dict(os.environ, PYTHONPATH=str(ROOT), XLA_FLAGS="--xla_force_host_platform_device_count=2",
             JAX_PLATFORMS="cpu")
  return subprocess.run([*prefix, sys.executable, "-c", textwrap.dedent(script), *map(str, args)],
                        check=False, capture_output=True, text=True, timeout=timeout, env=env)


def test_sigkill_during_a_save_keeps_the_previous_checkpoint(tmp_path):
  folder = tmp_path / "run" / "checkpoints"
  proc = _python("""
    import os, signal, sys
    import jax.numpy as jnp
    from graspjax.training.checkpoint import Checkpointer
    ckpt = Checkpointer(sys.argv[1])
    state = lambda v: {"step": jnp.asarray(v), "w": jnp.full((1024, 1024), float(v))}
    ckpt.save(1, state(1))
    ckpt.wait_until_finished()
    ckpt.save(2, state(2))
    os.kill(os.getpid(), signal.SIGKILL)  # the second save is in flight
  """, folder)
  assert proc.returncode == -signal.SIGKILL, proc.stderr
  device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
  abstract = {"step": jax.ShapeDtypeStruct((), jnp.int32, sharding=device),
              "w": jax.ShapeDtypeStruct((1024, 1024), jnp.float32, sharding=device)}
  with Checkpointer(folder) as ckpt:
    step, restored = ckpt.restore_latest_intact(abstract)
    assert step in (1, 2) and int(restored["step"]) == step  # 2 only if it finished in time
    assert np.all(np.asarray(restored["w"]) == step)
    ckpt.save(2, {"step": jnp.asarray(2), "w": jnp.full((1024, 1024), 2.0)})
  with Checkpointer(folder) as ckpt:
    assert ckpt.restore_latest_intact(abstract)[0] == 2


def test_asyncio_reports_of_orbax_tasks_are_dropped_and_others_kept():
  """A restore that fails on several arrays leaves the later failures in Orbax's tasks, and
  asyncio logs each ("Task exception was never retrieved", with a traceback) when the task
  is collected, at no fixed time: those records go, any other task's stay."""

  def raised_in(filename):
    namespace = {}
    exec(compile("def fail():\n  raise ValueError('OUT_OF_RANGE: byte range')\n", filename,
                 "exec"), namespace)
    try:
      namespace["fail"]()
    except ValueError as e:
      return e

  ckpt_lib.install_noise_filters()
  seen = []

  class Keep(logging.Handler):
    def emit(self, record):
      seen.append(record.exc_info[1])

  logger, handler = logging.getLogger("asyncio"), Keep()
  logger.addHandler(handler)
  try:
    ours = raised_in(os.path.join(os.sep, "site-packages", "orbax", "checkpoint", "x.py"))
    theirs = raised_in(os.path.join(os.sep, "somewhere", "user_code.py"))
    for e in (ours, theirs):
      logger.error("Task exception was never retrieved", exc_info=(type(e), e, e.__traceback__))
  finally:
    logger.removeHandler(handler)
  assert seen == [theirs]


def test_unawaited_orbax_coroutines_are_not_reported_and_others_are():
  """A failed restore abandons Orbax's loop with coroutines it never ran; Python warns
  "coroutine ... was never awaited" when each is collected, at no fixed time and from
  whatever code runs then: those warnings go, any other coroutine's stay."""
  from orbax.checkpoint._src.metadata import array_metadata_store
  from orbax.checkpoint._src.serialization import serialization

  async def user_task():
    pass

  with warnings.catch_warnings(record=True) as caught:
    ckpt_lib.install_noise_filters()
    coroutines = [serialization._read_array_index_and_device_put(
        None, None, None, global_shape=None, new_shard_shape=None, dtype=None,
        byte_limiter=None, strict=True, dll=None, memory_kind=None),
                  array_metadata_store.Store()._get_array_metadatas(None), user_task()]
    del coroutines
    gc.collect()
  messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
  assert messages == [f"coroutine '{user_task.__qualname__}' was never awaited"]


def test_damaged_restore_shows_no_orbax_noise(tmp_path):
  """Orbax's own failure path (a checkpoint without digests, as older runs wrote them):
  the user sees the fallback line and the one-line refusal, nothing else."""
  folder = tmp_path / "run" / "checkpoints"
  proc = _python("""
    import sys
    from pathlib import Path
    import jax, jax.numpy as jnp
    import orbax.checkpoint as ocp
    from graspjax.training.checkpoint import Checkpointer, CheckpointError, abstract_with_sharding
    folder = Path(sys.argv[1])
    state = lambda v: {f"layer{i}": jnp.full((64, 256), v + i) for i in range(40)}
    options = ocp.CheckpointManagerOptions(create=True, enable_async_checkpointing=False)
    with ocp.CheckpointManager(folder, options=options) as manager:
      for step in (1, 2):
        manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state(step))))
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    abstract = abstract_with_sharding(state(0), jax.tree.map(lambda _: device, state(0)))
    def truncate(step):
      for f in (folder / str(step) / "state").rglob("d/*"):
        f.write_bytes(f.read_bytes()[:9])
    truncate(2)
    with Checkpointer(folder) as ckpt:
      step, restored = ckpt.restore_latest_intact(abstract)
      print("resumed", step, float(restored["layer3"][0, 0]))
      truncate(1)
      try:
        ckpt.restore_latest_intact(abstract)
      except CheckpointError as e:
        print("refused", e)
  """, folder)
  assert proc.returncode == 0, proc.stderr[-3000:]
  assert "resumed 1 4.0" in proc.stdout
  refused = [line for line in proc.stdout.splitlines() if line.startswith("refused")]
  assert len(refused) == 1 and f"every checkpoint of {tmp_path / 'run'} is damaged" in refused[0]
  stderr = [line for line in proc.stderr.splitlines() if line.strip()]
  assert len(stderr) == 1, proc.stderr[-3000:]
  warning = stderr[0].removeprefix(f"WARNING:{LOGGER}:")  # when a library set up logging
  assert warning.startswith(f"checkpoint 2 of {tmp_path / 'run'} is damaged (state/d/")
  assert warning.endswith(": truncated); resuming from 1")


def test_full_disk_during_an_async_save_is_one_line_naming_the_folder(tmp_path):
  if os.geteuid() != 0:
    pytest.skip("a tmpfs in a private mount namespace (unshare -m) needs root")
  mount = tmp_path / "small"
  mount.mkdir()
  mount_tmpfs = f"mount -t tmpfs -o size=256k tmpfs {mount}"
  probe = subprocess.run(["unshare", "-m", "sh", "-c", mount_tmpfs], check=False,
                         capture_output=True, text=True)
  if probe.returncode != 0:
    pytest.skip(f"unshare -m / mount tmpfs not permitted here: {probe.stderr.strip()}")
  folder = mount / "run" / "checkpoints"
  script = """
    import sys
    import jax
    from graspjax.training.checkpoint import Checkpointer, CheckpointError
    ckpt = Checkpointer(sys.argv[1])
    try:  # 3 MB that zstd cannot shrink
      ckpt.save(1, {f"w{i}": jax.random.normal(jax.random.key(i), (256, 256)) for i in range(12)})
      ckpt.close()
    except CheckpointError as e:
      print("refused", e)
      sys.exit(3)
  """
  in_namespace = ["unshare", "-m", "sh", "-c", mount_tmpfs + ' && exec "$@"', "sh"]
  proc = _python(script, folder, prefix=in_namespace)
  assert proc.returncode == 3, (proc.stdout, proc.stderr[-3000:])
  lines = proc.stdout.splitlines()
  assert len(lines) == 1, proc.stdout
  assert f"could not save checkpoint 1 of {mount / 'run'}: {folder}: no space left" in lines[0]
  assert "free some space" in lines[0]
  assert "Event loop is closed" not in proc.stderr, proc.stderr[-3000:]
  assert not proc.stderr.strip(), proc.stderr[-3000:]  # no traceback, no Orbax log line


def test_a_predictor_needs_no_optimizer_state(tmp_path):
  """``restore_for_inference`` (what predict and dump load) reads only the parameters and
  batch statistics: a run whose optimizer files are gone still predicts."""
  from test_train_common import tiny_config

  from graspjax.avn import trainer

  cfg = tiny_config("mesh_shape=[1]", "steps=2", "checkpoint_every=2", "log_every=1")
  result = trainer.train(cfg, tmp_path / "run")
  step_dir = tmp_path / "run" / "checkpoints" / "2" / "state"
  removed = [p for p in step_dir.iterdir() if p.name.startswith("opt_state")]
  assert removed, sorted(p.name for p in step_dir.iterdir())
  for p in removed:
    shutil.rmtree(p)
  model = trainer.restore_for_inference(tmp_path / "run")
  for name in ("params", "batch_stats"):
    got, want = model.variables[name], getattr(result["state"], name)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
