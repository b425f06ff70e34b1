"""Large-batch options of the trainers: the learning-rate rule for the global batch and the
choice of batch-norm statistics (global batch, or each device's shard through shard_map)."""

import math

import jax
import numpy as np
import pytest
from test_train_common import tiny_config

from graspjax import config as config_lib
from graspjax.avn import trainer as train
from graspjax.avn.trainer import OptimConfig, peak_learning_rate
from graspjax.training import mesh as mesh_lib


def test_peak_learning_rate_follows_the_named_rule():
  o = OptimConfig(learning_rate=1e-3, reference_batch=16)
  assert peak_learning_rate(o, 64) == pytest.approx(1e-3)
  lin = OptimConfig(learning_rate=1e-3, reference_batch=16, lr_scaling="linear")
  sq = OptimConfig(learning_rate=1e-3, reference_batch=16, lr_scaling="sqrt")
  assert peak_learning_rate(lin, 64) == pytest.approx(4e-3)
  assert peak_learning_rate(lin, 8) == pytest.approx(5e-4)
  assert peak_learning_rate(sq, 64) == pytest.approx(2e-3)
  assert peak_learning_rate(sq, 16) == pytest.approx(1e-3)
  with pytest.raises(config_lib.ConfigError, match="optim.lr_scaling"):
    peak_learning_rate(OptimConfig(lr_scaling="cubic"), 16)
  with pytest.raises(config_lib.ConfigError, match="optim.reference_batch"):
    peak_learning_rate(OptimConfig(reference_batch=0), 16)


def test_the_schedule_warms_up_to_the_scaled_peak():
  cfg = tiny_config("data.batch_size=32", "optim.lr_scaling=sqrt", "optim.reference_batch=8",
                    "optim.schedule=cosine", "optim.warmup_steps=10", "steps=100")
  sched = train.learning_rate_schedule(cfg)
  peak = 1e-3 * math.sqrt(32 / 8)
  assert float(sched(0)) == pytest.approx(0.0)
  assert float(sched(5)) == pytest.approx(peak / 2, rel=1e-5)
  assert float(sched(10)) == pytest.approx(peak, rel=1e-5)
  assert float(sched(100)) == pytest.approx(0.0, abs=1e-9)
  with pytest.raises(config_lib.ConfigError, match="bn_statistics"):
    tiny_config("bn_statistics=replica").validate()


class _Stepper:
  """One compiled step of ``cfg`` from its fresh initial state, applied to any host batch."""

  def __init__(self, cfg):
    self.cfg, self.mesh = cfg, train.make_mesh(cfg)
    state, self.shardings = train.create_state(cfg, self.mesh)
    self.initial = jax.device_get(state)
    self.step = train.make_train_step(cfg, self.shardings)

  def __call__(self, host_batch=None):
    """``(state before, state after, metrics, host batch)`` of one step on ``host_batch``
    (numpy arrays) or on the first random batch."""
    if host_batch is None:
      host_batch = jax.device_get(next(train.random_iterator(self.cfg, self.mesh)))
    state = jax.device_put(self.initial, self.shardings)  # the step donates its state
    new, metrics = self.step(state, mesh_lib.global_batch(host_batch, self.mesh), jax.random.key(0))
    return self.initial, jax.device_get(new), jax.device_get(metrics), host_batch


def _one_step(cfg, host_batch=None):
  return _Stepper(cfg)(host_batch)


# Adam with b1 = b2 = 0 and eps >> |g| updates by -lr * g / (|g| + eps) ~ -(lr / eps) * g:
# a step whose parameter change is the gradient times a known factor
SGD_LIKE = ["optim.learning_rate=1.0", "optim.b1=0.0", "optim.b2=0.0", "optim.eps=1000.0",
            "optim.grad_clip_norm=0", "optim.weight_decay=0"]
SGD_RATE = 1.0 / 1000.0


def _grads_of(before, after):
  return jax.tree.map(lambda a, b: (np.asarray(a, np.float64) - b) / SGD_RATE, before.params, after.params)


@pytest.mark.slow  # the default run keeps the one-device case
def test_per_device_statistics_are_each_shards_own():
  """4 devices, bn_statistics='device': the step's gradient is the mean of the gradients of
  the four shards, each computed alone on one device (its own batch statistics), its
  running statistics and loss the means of theirs; 'global' statistics give another step."""
  assert jax.device_count() >= 4
  before, after, metrics, batch = _one_step(
    tiny_config("mesh_shape=[4]", "bn_statistics=device", "data.batch_size=8", *SGD_LIKE))
  one = _Stepper(tiny_config("mesh_shape=[1]", "bn_statistics=global", "data.batch_size=2", *SGD_LIKE))
  # the slow twin: each device's two rows on their own
  shards = [one({k: v[2 * i:2 * i + 2] for k, v in batch.items()}) for i in range(4)]
  mean = lambda *x: np.mean(np.stack(x), axis=0)  # noqa: E731
  want = jax.tree.map(mean, *[_grads_of(b, a) for b, a, _, _ in shards])
  for g, w in zip(jax.tree.leaves(_grads_of(before, after)), jax.tree.leaves(want)):
    np.testing.assert_allclose(g, w, rtol=1e-3, atol=1e-4 * max(1.0, float(np.max(np.abs(w)))))
  for s, w in zip(jax.tree.leaves(after.batch_stats),
                  jax.tree.leaves(jax.tree.map(mean, *[a.batch_stats for _, a, _, _ in shards]))):
    np.testing.assert_allclose(s, w, rtol=1e-4, atol=1e-6)
  assert float(metrics["loss"]) == pytest.approx(np.mean([float(m["loss"]) for _, _, m, _ in shards]), rel=1e-5)
  _, after_global, _, _ = _one_step(
    tiny_config("mesh_shape=[4]", "bn_statistics=global", "data.batch_size=8", *SGD_LIKE), batch)
  differ = max(float(np.max(np.abs(np.asarray(a) - b))) for a, b in
               zip(jax.tree.leaves(after_global.batch_stats), jax.tree.leaves(after.batch_stats)))
  assert differ > 1e-4


def test_per_device_statistics_on_one_device_are_the_global_step():
  sets = ["mesh_shape=[1]", "data.batch_size=4"]
  _, a_dev, m_dev, batch = _one_step(tiny_config(*sets, "bn_statistics=device"))
  _, a_glob, m_glob, _ = _one_step(tiny_config(*sets, "bn_statistics=global"), batch)
  assert float(m_dev["loss"]) == pytest.approx(float(m_glob["loss"]), rel=1e-6)
  for x, y in zip(jax.tree.leaves(a_dev.params), jax.tree.leaves(a_glob.params)):
    np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7)
