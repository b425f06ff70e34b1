"""Simulated grasp execution in MuJoCo (CPU): the substitute for the paper's robot trials.

Modules, in dependency order:

* :mod:`graspjax.sim.shapes`: collision pieces of an object (exact primitives and
  convex pieces per procedural family; CoACD for other meshes, cached on disk by the
  mesh file's digest; a point-only ``nontextured.ply`` falls back to ``textured.obj``).
* :mod:`graspjax.sim.gripper`: the free-floating parallel-jaw gripper with the metric's
  boxes (:mod:`graspjax.gripper`) and force-limited, coupled fingers.
* :mod:`graspjax.sim.scene`: :class:`~graspjax.sim.scene.SimConfig` and the compiled
  scene (table, objects at their annotated poses, gripper).
* :mod:`graspjax.sim.attempt`: one attempt (approach open or at the grasp width, close,
  lift, hold) and its outcome.
* :mod:`graspjax.sim.run`: every row (or the metric's top k) of a dump folder, per-frame
  ``.npz`` outputs and a summary (what ``graspjax simulate`` calls).
* :mod:`graspjax.sim.agreement`: the metric's per-grasp verdicts against simulated
  success (confusion tables).
* :mod:`graspjax.sim.success`: sim-success@k (the metric's k best scored grasps per
  image) with a bootstrap interval, from ``simulate --top-k`` outputs.
* :mod:`graspjax.sim.ceiling`: the simulator's ceiling: metric-good label grasps executed
  alone and in clutter, both approach modes, by failure reason (``graspjax
  simulate-ceiling``).
* :mod:`graspjax.sim.intervals`: success-rate intervals that resample objects or scenes,
  and protocol seeds.
* ``data_tools.sim_protocols`` (beside the renderer it needs): the paper's single-object
  and clutter-clearing robot protocols, closed loop (render -> detect -> execute ->
  settle; what ``graspjax simulate-protocol`` calls; ``graspjax protocol-report`` pools
  runs of several seeds).

``mujoco`` is imported inside functions, so importing this package is cheap.
"""
