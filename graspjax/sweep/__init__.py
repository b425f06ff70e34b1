"""Paper studies as typed configs, run as cached, in-process stages (train -> dump -> evaluate).

* :mod:`.schema`: :class:`StudyConfig`, :class:`ExperimentConfig`, axes and trials, and
  their expansion into resolved trials;
* :mod:`.stages`: the stages (noisy copy, grasp tables, train, dump, evaluate) and the
  backend that runs them (the library, in process);
* :mod:`.keys`: what a stage's key hashes (resolved config, inputs' digests, code version);
* :mod:`.runner`: :class:`Sweep`, which materialises datasets, plans stages and runs what
  is missing on an engine (:mod:`graspjax.engines`: local, local processes, Ray);
* :mod:`.noise`: the depth-noise models (:class:`DepthNoise`: iid, z^2, correlated, holes) and
  the noisy copy of a dataset;
* :mod:`.views`: the dataset view a dump reads when the network input and the depth FAS
  searches come from two datasets (``noise_on=network|fas``);
* :mod:`.results`: records, Markdown tables, CSV and plots, bootstrap intervals (of a cell
  and of a paired difference between two cells).

Study files (``experiments/configs/study_*.py``) import their types from here.
"""

from graspjax.sweep.noise import DepthNoise, add_depth_noise, write_noisy_copy
from graspjax.sweep.results import (bootstrap_interval, default_workdir, difference_interval,
                                    markdown_table, results_to_records, seed_difference_interval,
                                    write_study_results)
from graspjax.sweep.runner import Sweep, TrialJob, run_stage
from graspjax.sweep.schema import (ALL_SPLITS, METRICS, SPLITS, Axis, AxisValue, ExperimentConfig,
                                   PlotSpec, ResolvedTrial, StudyConfig, SweepError, TableSpec, Trial,
                                   apply_experiment_overrides, expand_trials, load_study,
                                   resolve_noise)
from graspjax.sweep.stages import (Context, DatasetRef, DumpStage, EvaluateStage, Library,
                                       NoisyStage, Stage, TablesStage, TrainStage, TrialPlan,
                                       check_test_dataset, plan_trial)

__all__ = [
  "ALL_SPLITS", "METRICS", "SPLITS", "Axis", "AxisValue", "Context", "DatasetRef", "DepthNoise",
  "DumpStage", "EvaluateStage",
  "ExperimentConfig", "Library", "NoisyStage", "PlotSpec", "ResolvedTrial", "Stage", "StudyConfig",
  "Sweep", "SweepError", "TableSpec", "TablesStage", "TrainStage", "Trial", "TrialJob", "TrialPlan",
  "add_depth_noise", "apply_experiment_overrides", "bootstrap_interval", "check_test_dataset",
  "default_workdir",
  "difference_interval", "expand_trials", "load_study", "markdown_table", "plan_trial",
  "resolve_noise", "results_to_records", "run_stage", "seed_difference_interval", "write_noisy_copy",
  "write_study_results",
]
