"""Training through the soft FAS (graspjax/avn/softfas_trainer.py): gradients, finite differences,
the AVH-only step, training that raises the expected feasibility, runs that dump like AVN runs."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_train_common import REPO, TINY_OVERRIDES

from graspjax import config as config_lib
from graspjax import geometry
from graspjax import registry as models
from graspjax.avn import softfas_trainer as S
from graspjax.avn import trainer as train
from graspjax.search import soft as soft_lib

SOFTFAS_TINY = str(REPO / "experiments" / "configs" / "train_softfas_tiny.py")
NET_WH = (64, 64)  # 16 x 16 cells
F_PX = 60.0
# the tiny random-data model on a 64x64 input, 4 views x 2 angles, 32 candidates per image
OVERRIDES = [o for o in TINY_OVERRIDES if not o.startswith(("data.image_wh", "labels.grid", "model.num_views",
                                                            "labels.num_views"))] + [
  "data.image_wh=[64,64]", "labels.grid=[16,16]", "model.num_views=4", "labels.num_views=4",
  "softfas.fas.window=24", "softfas.top_n=32", "softfas.top_k=4", "data.batch_size=2", "mesh_shape=[1]",
  "softfas.fas.widths=[0.02,0.05,0.08]", "softfas.fas.deltas=[-0.01,0.0,0.01]",  # 9 of the 50 (speed)
]


def softfas_config(*extra, variant=""):
  """The tiny soft-FAS config of ``variant`` ('', 'dims', 'avh'), both weights 1 unless 'avh'."""
  weights = [] if variant == "avh" else ["softfas.weight_feasibility=1.0", "softfas.weight_quality=1.0"]
  return config_lib.load_config(f"{SOFTFAS_TINY}:{variant}" if variant else SOFTFAS_TINY,
                                OVERRIDES + weights + list(extra))


def boxes_scene(seed):
  """One frame: a table at 0.50 m with two boxes on it (tops at 0.45 / 0.47 m), seen from
  above by a 60 px pinhole; a random RGB and a random sparse 'avh' label (quality)."""
  rng = np.random.default_rng(seed)
  w, h = NET_WH
  K = geometry.intrinsics_matrix(F_PX, F_PX, (w - 1) / 2, (h - 1) / 2)
  v, u = np.mgrid[0:h, 0:w].astype(np.float64)
  x, y = (u - K[0, 2]) / F_PX, (v - K[1, 2]) / F_PX
  depth = np.full((h, w), 0.50)
  for (cx, cy, sx, sy, top) in ((-0.06 + 0.02 * rng.standard_normal(), 0.0, 0.02, 0.04, 0.45),
                                (0.07, 0.03 * rng.standard_normal(), 0.035, 0.02, 0.47)):
    depth[(np.abs(x * top - cx) < sx) & (np.abs(y * top - cy) < sy)] = top
  return {
    "rgb": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
    "depth": depth.astype(np.float32),
    "K": K.astype(np.float32),
    "camera_pose": np.eye(4, dtype=np.float32),
    "avh": (rng.random((16, 16, 8)) < 0.3).astype(np.float32) * rng.uniform(0.1, 1.0, (16, 16, 8)).astype(np.float32),
    "valid": np.bool_(True),
  }


@pytest.fixture(scope="module")
def fixture_batch():
  frames = [boxes_scene(s) for s in (0, 1)]
  return {k: jnp.asarray(np.stack([f[k] for f in frames])) for k in frames[0]}


def _state(cfg):
  return jax.device_get(S.init_state(jax.random.key(cfg.seed), cfg))


def _soft_part(cfg, batch):
  """The new loss alone (the objective minus the AVH loss, less its constant weights) as
  ``f(params, gripper) -> (value, metrics)``: ``value`` is ``-(w_F E[F] + w_q E[F q])``
  (plus the calibration term with learn_dims), small numbers for float32 differences."""
  state = _state(cfg)
  targets = batch["avh"]
  s = cfg.softfas

  def f(params, gripper):
    _, (_, extra) = S.objective(params, gripper, state.batch_stats, batch, targets, targets, cfg, True)
    value = -(s.weight_feasibility * extra["expected_feasibility"] + s.weight_quality * extra["expected_quality"])
    if s.learn_dims:
      value = value + s.weight_calibration * extra["calibration"]
    return value, extra

  return state, jax.jit(f)


@pytest.mark.slow  # the finite-difference test checks the same gradient
def test_gradient_reaches_the_avn_and_the_gripper(fixture_batch):
  cfg = softfas_config(variant="dims")
  state, f = _soft_part(cfg, fixture_batch)
  (value, extra), (g_params, g_gripper) = jax.jit(jax.value_and_grad(f, argnums=(0, 1), has_aux=True))(
    state.params, state.gripper)
  extra = jax.device_get(extra)
  # the fixture gives a spread of soft feasibilities, so the ranking has something to learn
  per = extra["candidates"]
  feas = np.asarray(per["feasibility"])[np.asarray(per["mask"])]
  assert feas.max() > 0.5 and feas.min() < 0.1, feas
  assert float(extra["mean_feasibility"]) == pytest.approx(feas.mean(), rel=1e-4)
  assert float(extra["covered_fraction"]) > 0.9 and float(extra["images"]) == 2
  leaves = jax.tree.leaves(g_params)
  assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves)
  head = float(jnp.linalg.norm(g_params["head"]["kernel"]))
  assert head > 1e-4, head  # through the candidates' confidences into the head ...
  enc = [float(jnp.linalg.norm(g)) for g in jax.tree.leaves(g_params) if g.ndim == 4]
  assert max(enc) > 1e-5  # ... and further down
  # the learned dimensions get a gradient (through the soft FAS), the others none
  g_gripper = np.asarray(g_gripper)
  assert np.all(np.isfinite(g_gripper))
  learned = [S.DIM_FIELDS.index(n) for n in cfg.softfas.learn_dims]
  assert np.all(np.abs(g_gripper[learned]) > 1e-6), g_gripper


@pytest.mark.slow  # the default run keeps the soft search's finite differences (test_fas_soft)
def test_finite_differences_of_the_new_loss(fixture_batch):
  # (a) the ranking terms along a random direction of the AVN parameters (unit norm over
  # all of them: the step moves the outputs by less than the gaps between candidates)
  cfg = softfas_config()
  state, f = _soft_part(cfg, fixture_batch)
  value = lambda p, g: f(p, g)[0]  # noqa: E731
  g_params = jax.grad(value)(state.params, state.gripper)
  rng = np.random.default_rng(0)
  leaves, tree = jax.tree.flatten(state.params)
  direction = [rng.standard_normal(x.shape).astype(np.float32) for x in leaves]
  norm = np.sqrt(sum(float((d * d).sum()) for d in direction))
  direction = jax.tree.unflatten(tree, [d / norm for d in direction])
  h = 1e-2
  shift = lambda s: jax.tree.map(lambda p, d: p + s * d, state.params, direction)  # noqa: E731
  fd = (float(value(shift(h), state.gripper)) - float(value(shift(-h), state.gripper))) / (2 * h)
  analytic = sum(float(jnp.sum(g * d)) for g, d in zip(jax.tree.leaves(g_params), jax.tree.leaves(direction)))
  assert abs(analytic) > 1e-4
  np.testing.assert_allclose(analytic, fd, rtol=0.03, atol=2e-6)
  # (b) the learned log-scales of the gripper (the calibration term through the soft FAS;
  # the candidates' weights are constants of it, so only the gripper is moved)
  cfg = softfas_config(variant="dims")
  state, f = _soft_part(cfg, fixture_batch)
  value = lambda p, g: f(p, g)[0]  # noqa: E731
  g_gripper = jax.grad(value, argnums=1)(state.params, state.gripper)
  for name in cfg.softfas.learn_dims:
    i = S.DIM_FIELDS.index(name)
    e = np.zeros(len(S.DIM_FIELDS), np.float32)
    e[i] = 1e-2
    fd = (float(value(state.params, state.gripper + e)) - float(value(state.params, state.gripper - e))) / 2e-2
    np.testing.assert_allclose(float(g_gripper[i]), fd, rtol=0.05, atol=1e-3, err_msg=name)


def test_inactive_step_is_the_avh_step_bit_for_bit(fixture_batch):
  cfg = softfas_config(variant="avh")
  assert not cfg.softfas.active
  mesh = train.make_mesh(cfg)
  state, shardings = S.create_state(cfg, mesh)
  base, base_shardings = train.create_state(cfg, mesh)
  rng = jax.random.key(0)
  new, m = S.make_train_step(cfg, shardings)(state, fixture_batch, rng)
  new_base, m_base = train.make_train_step(cfg, base_shardings)(base, fixture_batch, rng)
  for a, b in zip(jax.tree.leaves(new.params), jax.tree.leaves(new_base.params)):
    assert np.array_equal(np.asarray(a), np.asarray(b))
  assert float(m["loss"]) == float(m_base["loss"])


@pytest.mark.slow
def test_training_raises_the_expected_feasibility(fixture_batch):
  """20 steps on the fixture: with the soft-FAS terms the expected feasibility of the
  top candidates rises, and by more than with the AVH loss alone."""
  rng = jax.random.key(0)

  def run(variant):
    cfg = softfas_config("optim.learning_rate=3e-3", "softfas.weight_quality=0.0", variant=variant)
    mesh = train.make_mesh(cfg)
    state, shardings = S.create_state(cfg, mesh)
    step = S.make_train_step(cfg, shardings)
    probe = jax.jit(lambda st: S.softfas_terms(
      train.avn.apply({"params": st.params, "batch_stats": st.batch_stats}, fixture_batch, cfg.model,
                      train=False)[0], fixture_batch, fixture_batch["avh"], st.gripper,
      dataclasses.replace(cfg, softfas=dataclasses.replace(cfg.softfas, weight_feasibility=1.0)))
      ["expected_feasibility"])
    before = float(probe(state))
    for _ in range(20):
      state, _ = step(state, fixture_batch, rng)
    return before, float(probe(state))

  before, after = run("")
  before_avh, after_avh = run("avh")
  assert before == pytest.approx(before_avh)  # same init
  assert after > before + 0.05, (before, after)
  assert after - before > (after_avh - before_avh) + 0.03, (before, after, before_avh, after_avh)


@pytest.mark.slow
def test_a_run_restores_and_reads_as_an_avn_run(tmp_path):
  cfg = softfas_config("steps=2", "log_every=1", "checkpoint_every=2", "softfas.fas.window=16",
                       variant="dims")
  out = models.train(cfg, tmp_path / "run")
  assert out["step"] == 2
  gripper = json.loads((tmp_path / "run" / "gripper.json").read_text())
  assert sorted(gripper["dump_set"]) == sorted(f"fas.{n}={gripper['dims'][n]:.6g}" for n in cfg.softfas.learn_dims)
  lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
  assert {"expected_feasibility", "avh_loss", "dims.finger_width"} <= set(lines[-1])
  base = train.load_run_config(tmp_path / "run")
  assert type(base) is train.TrainConfig and base == S.base_config(cfg)
  model = train.restore_for_inference(tmp_path / "run")
  _, state = S.restore(tmp_path / "run")
  for a, b in zip(jax.tree.leaves(model.variables["params"]), jax.tree.leaves(state.params)):
    assert np.array_equal(np.asarray(a), np.asarray(b))
  assert float(np.abs(np.asarray(state.gripper)).max()) > 0  # the log-scales moved and were saved
  avh = model.predict_avh(np.zeros((64, 64, 3), np.uint8))
  assert avh.shape == (16, 16, 8)
  # fine-tuning from it: init_from loads its params
  cfg2 = softfas_config("steps=1", "softfas.fas.window=16", f"softfas.init_from={tmp_path / 'run'}")
  state2, _ = S.create_state(cfg2, train.make_mesh(cfg2))
  for a, b in zip(jax.tree.leaves(state2.params), jax.tree.leaves(state.params)):
    assert np.array_equal(np.asarray(a), np.asarray(b))
  with pytest.raises(config_lib.ConfigError, match="learn_dims"):
    softfas_config("softfas.learn_dims=[finger]").validate()


@pytest.mark.slow  # the default run keeps the inactive step, bit for bit
def test_factored_soft_fas_is_the_reference(fixture_batch):
  """The training kernel against graspjax.search.soft.soft_fas (its slow twin): values and the
  gradients w.r.t. the gripper dimensions, on every class of a grid of cells, with and
  without a corridor."""
  from graspjax.search import fas

  depth, K = fixture_batch["depth"][0], fixture_batch["K"][0]
  rot = geometry.class_rotations(4, 2)
  cells = [(v, u) for v in range(3, 60, 7) for u in range(3, 60, 7)]
  pts = [geometry.back_project(jnp.array([u, v], jnp.float32), depth[v, u], K) for v, u in cells]
  point = jnp.repeat(jnp.stack(pts), 8, 0)
  rotation = jnp.tile(rot, (len(cells), 1, 1))
  for cfg in (fas.FASConfig(window=24, widths=(0.02, 0.05, 0.08), deltas=(-0.01, 0.0, 0.01)),
              fas.FASConfig(window=24, deltas=(-0.01, 0.01), corridor_length=0.03)):
    dims = fas.gripper_dims(cfg)
    ref = jax.jit(lambda dm: soft_lib.soft_fas(depth, K, point, rotation, cfg, dm, 3e-3, 0.5))  # noqa: B023
    new = jax.jit(lambda dm: S.soft_fas_factored(depth, K, point, rotation, cfg, dm, 3e-3, 0.5))  # noqa: B023
    a, b = ref(dims), new(dims)
    assert float(a.feasibility.max()) > 0.9 and float(a.feasibility.min()) < 0.01  # a mix of verdicts
    for name in ("feasibility", "width", "delta", "config_feasibility", "weights"):
      np.testing.assert_allclose(np.asarray(getattr(b, name)), np.asarray(getattr(a, name)), rtol=2e-4,
                                 atol=2e-5, err_msg=name)
    ga = jax.grad(lambda dm: ref(dm).feasibility.sum())(dims)  # noqa: B023
    gb = jax.grad(lambda dm: new(dm).feasibility.sum())(dims)  # noqa: B023
    for name in fas.GripperDims._fields:
      np.testing.assert_allclose(float(getattr(gb, name)), float(getattr(ga, name)), rtol=2e-3,
                                 atol=1e-2, err_msg=name)

