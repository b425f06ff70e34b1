"""``graspjax sweep STUDY.py``: run a paper study (train -> dump -> evaluate per trial).

The work is :class:`graspjax.sweep.Sweep`; the datasets it builds come from
:func:`data_tools.build.build_preset`.
"""

from __future__ import annotations


def register(sub) -> None:
  p = sub.add_parser(
    "sweep", help="run a study config's trials (resumable; local, local processes or Ray)",
    description="Expand a study config (experiments/configs/study_*.py[:arg]) into trials, "
    "run the missing stages in process, and write results.json/.csv/.md and plots/ in the "
    "workdir. Rerunning with the same workdir skips every finished stage and trial; a stage "
    "reruns when its resolved config, its inputs or its kind's declared version changed.")
  p.add_argument("study", help="study config file, e.g. experiments/configs/study_main.py:small")
  p.add_argument("--workdir", default=None, help="output folder (default runs/sweeps/<study name>)")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override on every trial: ExperimentConfig fields (source=gt), or "
                 "train.K=V / tables.K=V / dump.K=V / evaluate.K=V for that stage's config; "
                 "noise.K=V the test-depth noise model (noise.kind=iid|z2|correlated|holes) and "
                 "noise_on=both|network|fas where it acts")
  p.add_argument("--stages", default=None, metavar="DIR",
                 help="stage store (default WORKDIR/stages); studies given the same store share "
                 "identical stages, e.g. one trained model between the main, noise and cross studies")
  p.add_argument("--engine", default="local",
                 help="local (stages one after another, here), local:N (N processes) or "
                 "ray[:ADDRESS][,KEY=VALUE...] (a Ray cluster; default address $RAY_ADDRESS or a "
                 "local instance), e.g. ray:auto,accelerator=gpu,accelerator_cpus=8: train and dump "
                 "stages then each ask for a GPU (docs/studies.md)")
  p.add_argument("--only", action="append", default=[], metavar="TRIAL", help="run only this trial (repeatable)")
  p.add_argument("--dry-run", action="store_true", help="list trials and stages (done or not) and exit")
  p.add_argument("--quiet", action="store_true", help="no progress bars")
  p.set_defaults(func=run)


def run(args) -> int:
  from data_tools.build import build_preset
  from graspjax import sweep as sweep_lib

  study = sweep_lib.load_study(args.study)
  workdir = args.workdir or sweep_lib.default_workdir(study)
  sweep = sweep_lib.Sweep(study, workdir, args.overrides, dataset_builder=build_preset,
                          progress=not args.quiet, only=args.only, stages=args.stages)
  if args.dry_run:
    print("\n".join(sweep.describe()))
    return 0
  sweep.run(engine=args.engine)
  print(f"results: {workdir}/results.md, {workdir}/results.csv")
  return 0
