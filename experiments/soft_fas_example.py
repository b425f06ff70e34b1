"""Tutorial: differentiate a grasp search with respect to depth, pose and gripper.

The Fast Analytic Search (graspjax.search.fas.fas) turns a candidate (contact point p, rotation
R) into a grasp by trying every (width, delta) on a grid and keeping the first one whose
fingers and palm hold no depth point and whose grasp space holds enough. Its soft twin,
graspjax.search.soft.soft_fas, replaces each point-in-box test by sigmoids of signed distances
(temperature tau, metres) and the "first feasible" choice by a softmax, so the
feasibility, the expected width and the expected delta are smooth functions of

  * the depth image (every pixel),
  * the candidate's pose (p, R),
  * the gripper's dimensions (graspjax.search.fas.GripperDims: finger width, jaw height, ...),

and jax.grad goes through the whole search. This script builds a depth image of a box on
a table, runs the hard and the soft search on one candidate, takes the three gradients,
checks each against a central finite difference, repeats one with the occlusion-aware
search (FASConfig.occlusion_thickness), and finally uses the pose gradient to move a
rejected candidate until the HARD search accepts it. Every check is asserted; the script
exits non-zero if one fails. About 20-40 s on a laptop CPU.

Usage: .venv/bin/python experiments/soft_fas_example.py
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from graspjax import geometry  # noqa: E402
from graspjax.search import fas  # noqa: E402
from graspjax.search import soft as soft_lib  # noqa: E402

TAU, COUNT_TAU = 3e-3, 0.5  # soft temperatures: 3 mm on box faces, half a point on counts


def box_on_table(hw=(120, 160), f=220.0):
  """Depth image (metres) seen from straight above: a table at 0.60 m and a box whose top
  face, 4 cm x 8 cm, is at 0.55 m. Returns ``(depth (H, W) float32, K (3, 3))``."""
  K = np.array([[f, 0, (hw[1] - 1) / 2], [0, f, (hw[0] - 1) / 2], [0, 0, 1]], np.float32)
  v, u = np.mgrid[0:hw[0], 0:hw[1]].astype(np.float64)
  x, y = (u - K[0, 2]) / f, (v - K[1, 2]) / f  # ray slopes
  depth = np.full(hw, 0.60)
  top = 0.55
  depth[(np.abs(x * top) < 0.02) & (np.abs(y * top) < 0.04)] = top
  return depth.astype(np.float32), K


def skew(w):
  return jnp.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def check(name, grad, fd, rtol=0.05, atol=1e-3):
  """Print a gradient beside its finite difference and assert that they agree."""
  grad, fd = np.atleast_1d(np.asarray(grad, np.float64)), np.atleast_1d(np.asarray(fd, np.float64))
  ok = np.allclose(grad, fd, rtol=rtol, atol=atol)
  print(f"  {name:34s} grad {np.array2string(grad, precision=4)}  finite diff "
        f"{np.array2string(fd, precision=4)}  {'OK' if ok else 'MISMATCH'}")
  assert ok, name


def main():
  t0 = time.perf_counter()
  depth, K = box_on_table()
  cfg = fas.FASConfig(window=96)  # the paper's grid: widths 1..10 cm x deltas -2..2 cm
  # a top-down candidate on the box: approach +z (down), closing along y (the box is 8 cm long there)
  p = jnp.array([0.004, 0.0, 0.55], jnp.float32)
  R = geometry.viewpoint_to_matrix(jnp.array([0.0, 0.0, 1.0]), jnp.array(0.0))
  print("1. hard FAS on one candidate (the box is 8 cm long between the fingers)")
  hard = fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), p[None], R[None], cfg)
  print(f"  valid {bool(hard.valid[0])}, width {float(hard.width[0]):.3f} m, delta "
        f"{float(hard.delta[0]):+.3f} m, window covers the gripper: {bool(hard.covered[0])}")
  assert bool(hard.valid[0]) and bool(hard.covered[0])

  print("2. soft FAS: the same search with sigmoids; it tends to the hard one as tau -> 0")
  soft_jit = jax.jit(soft_lib.soft_fas_candidate, static_argnums=4)
  widths, deltas = fas.search_order(cfg)
  for tau, count_tau in ((TAU, COUNT_TAU), (1e-3, 0.1), (1e-5, 0.01)):
    s = soft_jit(jnp.asarray(depth), jnp.asarray(K), p, R, cfg, None, tau, count_tau)
    k = int(s.weights.argmax())
    print(f"  tau {tau:.0e} m: feasibility {float(s.feasibility):.3f}, expected width "
          f"{float(s.width):.4f} m, delta {float(s.delta):+.4f} m; most likely ({widths[k]:.2f}, {deltas[k]:+.2f})")
  assert widths[k] == float(hard.width[0]) and deltas[k] == float(hard.delta[0])

  # The candidate's pixel window is a discrete choice (which pixels are read): fix it, so
  # that the function is smooth in every argument and finite differences are meaningful.
  v0, u0, _ = fas.window_origin(p, R, jnp.asarray(K), depth.shape, cfg)

  def search(depth, dp, dw, dims, config=cfg):
    """Soft FAS of the candidate moved by dp (m) and turned by the axis-angle dw (rad)."""
    return soft_lib.soft_fas_candidate(depth, jnp.asarray(K), p + dp, jax.scipy.linalg.expm(skew(dw)) @ R,
                                  config, dims, TAU, COUNT_TAU, origin=(v0, u0))

  dims0 = fas.gripper_dims(cfg)
  z3 = jnp.zeros(3)
  d0 = jnp.asarray(depth)
  feas = jax.jit(lambda *a: search(*a).feasibility)
  base = float(feas(d0, z3, z3, dims0))
  print(f"3. gradients at tau = {TAU} m (feasibility {base:.3f})")

  # (a) depth image: one gradient per pixel; it lives on the pixels near the gripper
  g_depth = np.asarray(jax.grad(feas, argnums=0)(d0, z3, z3, dims0))
  vi, ui = np.unravel_index(np.abs(g_depth).argmax(), g_depth.shape)
  print(f"  d feasibility / d depth: {(np.abs(g_depth) > 1e-3).sum()} pixels with |grad| > 1e-3 /m, "
        f"largest at pixel (u={ui}, v={vi}), depth {depth[vi, ui]:.3f} m")
  h = 2e-4
  bump = jnp.zeros_like(d0).at[vi, ui].set(h)
  check(f"depth at (u={ui}, v={vi}) [1/m]", g_depth[vi, ui],
        (feas(d0 + bump, z3, z3, dims0) - feas(d0 - bump, z3, z3, dims0)) / (2 * h))

  # (b) pose: translation (m) and rotation (axis-angle, rad)
  g_t, g_w = jax.grad(feas, argnums=(1, 2))(d0, z3, z3, dims0)
  eye = np.eye(3, dtype=np.float32)
  h_t, h_w = 2e-4, 2e-3
  fd_t = [(feas(d0, h_t * e, z3, dims0) - feas(d0, -h_t * e, z3, dims0)) / (2 * h_t) for e in eye]
  fd_w = [(feas(d0, z3, h_w * e, dims0) - feas(d0, z3, -h_w * e, dims0)) / (2 * h_w) for e in eye]
  check("translation (x, y, z) [1/m]", g_t, fd_t, atol=0.1)
  check("rotation (axis-angle) [1/rad]", g_w, fd_w, atol=0.01)

  # (c) gripper: expected width w.r.t. every dimension (a GripperDims pytree of scalars)
  width = jax.jit(lambda dims: search(d0, z3, z3, dims).width)
  g_dims = jax.grad(width)(dims0)
  for field in ("finger_width", "height", "grasp_depth"):
    h_d = 2e-4
    step = lambda s: dims0._replace(**{field: getattr(dims0, field) + s})  # noqa: E731
    check(f"expected width / {field} [m/m]", getattr(g_dims, field),
          (width(step(h_d)) - width(step(-h_d))) / (2 * h_d), atol=2e-3)

  print("4. the occlusion-aware search (space up to 2 cm behind the surface is occupied)")
  occ = dataclasses.replace(cfg, occlusion_thickness=0.02)
  feas_occ = jax.jit(lambda dp: search(d0, dp, z3, dims0, occ).feasibility)
  g_occ = jax.grad(feas_occ)(z3)
  fd_occ = [(feas_occ(h_t * e) - feas_occ(-h_t * e)) / (2 * h_t) for e in eye]
  print(f"  feasibility {float(feas_occ(z3)):.3f} (plain: {base:.3f})")
  check("translation, occlusion on [1/m]", g_occ, fd_occ, atol=0.1)

  print("5. use it: climb log-feasibility in translation from a rejected candidate")
  p_bad = jnp.array([0.0, 0.012, 0.55], jnp.float32)  # 12 mm off along the closing axis: a finger lands on the box
  v1, u1, _ = fas.window_origin(p_bad, R, jnp.asarray(K), depth.shape, cfg)

  def log_feas(dp):
    return jnp.log(soft_lib.soft_fas_candidate(d0, jnp.asarray(K), p_bad + dp, R, cfg, None, TAU, COUNT_TAU,
                                          origin=(v1, u1)).feasibility + 1e-12)

  step_fn = jax.jit(lambda dp: dp + 1e-4 * jnp.clip(jax.grad(log_feas)(dp), -50, 50))
  dp = z3
  for _ in range(40):
    dp = step_fn(dp)
  before = fas.fas_jit(d0, jnp.asarray(K), p_bad[None], R[None], cfg)
  after = fas.fas_jit(d0, jnp.asarray(K), (p_bad + dp)[None], R[None], cfg)
  print(f"  soft feasibility {float(jnp.exp(log_feas(z3))):.3f} -> {float(jnp.exp(log_feas(dp))):.3f} "
        f"after moving {np.array2string(np.asarray(dp) * 1000, precision=1)} mm; hard FAS: "
        f"valid {bool(before.valid[0])} -> {bool(after.valid[0])} (width {float(after.width[0]):.2f} m)")
  assert not bool(before.valid[0]) and bool(after.valid[0])
  print(f"all checks passed in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
  main()
