"""``graspjax train``: train a model from a config file (one host or many).

The config file's ``get_config(arg)`` picks the model: a :class:`graspjax.avn.trainer.TrainConfig`
trains the AVN; the comparators' configs train theirs (:data:`graspjax.registry.TRAINERS`).
"""

from __future__ import annotations

import os

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "train",
    help="train the Angle-View Net (or a comparator): config file + --set overrides; resumes in --workdir",
    description=(
      "Train the model a config file describes. Resumes from the latest checkpoint in --workdir "
      "(params, optimizer, batch stats, step and the data iterator). Multi-host: pass "
      "--coordinator/--num-processes/--process-id (or set JAX_COORDINATOR_ADDRESS, "
      "JAX_NUM_PROCESSES, JAX_PROCESS_ID), or --distributed to let jax.distributed.initialize() "
      "detect the cluster (SLURM, TPU, ...)."
    ),
  )
  p.add_argument("--config", required=True, help="experiments/configs/NAME.py[:arg]")
  p.add_argument("--workdir", required=True, help="run directory (config.json, metrics.jsonl, checkpoints/)")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                 help="override a config field (dotted), e.g. --set optim.learning_rate=3e-4")
  p.add_argument("--allow-changed-config", action="store_true",
                 help="continue a run in --workdir although its config.json differs (default: refuse)")
  p.add_argument("--distributed", action="store_true",
                 help="call jax.distributed.initialize() with auto-detected settings")
  p.add_argument("--coordinator", default=os.environ.get("JAX_COORDINATOR_ADDRESS", ""),
                 help="host:port of process 0 (multi-process runs)")
  p.add_argument("--num-processes", type=int, default=int(os.environ.get("JAX_NUM_PROCESSES", "0") or 0))
  p.add_argument("--process-id", type=int, default=int(os.environ.get("JAX_PROCESS_ID", "-1") or -1))
  p.set_defaults(func=run)


def run(args) -> int:
  import json
  import sys

  import jax

  from graspjax import config as config_lib
  from graspjax import registry as models
  from graspjax.avn import trainer as train

  if args.coordinator:
    if args.num_processes < 1 or args.process_id < 0:
      raise ValueError("--coordinator needs --num-processes and --process-id")
    jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
  elif args.distributed:
    jax.distributed.initialize()
  cfg = config_lib.load_config(args.config, args.set)
  _common.check_training_data(cfg)
  try:
    result = models.train(cfg, args.workdir, allow_changed=args.allow_changed_config)
  except train.NonFiniteLossError as e:
    print(f"graspjax train: stopped: {e}", file=sys.stderr)
    return 3
  if jax.process_index() == 0:
    print(json.dumps({k: result[k] for k in ("step", "train", "eval") if k in result}, default=str))
  return 0
