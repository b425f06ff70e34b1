"""Analysis tools for finished runs, sweeps and dumps: ``python -m experiments.analysis NAME ARGS``.

:data:`TOOLS` names each with a one-line description (``python -m experiments.analysis``
lists them); every tool is a module with ``main(argv) -> int`` and its own ``--help``.
"""

TOOLS: dict[str, str] = {
  "paired_difference": "paired AP differences between rows of sweeps, bootstrap 95% intervals",
  "outcomes": "a sweep's rows: AP beside the share of scored grasps that collide or are empty",
  "sim_rank": "sim-success@k beside AP per method, and the rank correlation between them",
  "sim_agreement": "per-grasp agreement of simulated execution with the metric (a sim_rank run)",
  "crosscheck_dump": "score dump frames with our evaluator and with graspnetAPI, and compare",
  "eval_avh": "held-out AVH precision / recall at top-k of a trained AVN, per test split",
  "plot_training": "training curves (loss, held-out precision@k) of train workdirs, as PNG and table",
}
"""Tool name (module of this package) -> what it does, in one line."""
