"""``graspjax simulate-protocol``: the paper's single-object and clutter-clearing robot
protocols in simulation (render -> detect -> execute the top grasp, closed loop).

The work is :func:`data_tools.sim_protocols.run_protocol` (beside the renderer it re-renders
scenes with); bad input raises (a ValueError) and the CLI's error boundary prints it as one
line with exit code 2.
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "simulate-protocol", help="the paper's single-object / clutter-clearing trials in MuJoCo",
    description="Closed-loop trials: render the tabletop, detect grasps, execute the best one in "
    "MuJoCo, settle, repeat (docs/simulation.md). Writes OUT/protocol.json and OUT/protocol.md.")
  p.add_argument("--protocol", required=True, choices=("single", "clutter"))
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  _common.add_scene_args(p, "clutter: the scenes to clear; single: the first scene's recorded "
                         "cameras are the views")
  p.add_argument("--source", required=True,
                 choices=("avn", "gt", "gt_friction", "oracle_labels", "random", "pointnet",
                          "ggcnn", "chu"),
                 help="a trained model (avn, pointnet, ggcnn, chu), random orientations + FAS, or "
                 "an oracle: gt / gt_friction (binary / 1.1 - mu ground-truth AVH + FAS), "
                 "oracle_labels (label grasps, lowest mu first, clear of the table)")
  p.add_argument("--checkpoint", default="", help="training workdir (avn or a comparator)")
  p.add_argument("--image-wh", default="384,288", help="network input W,H (sources gt / random)")
  p.add_argument("--model-ids", default="", help="single: these model ids")
  p.add_argument("--objects", type=int, default=9, help="single: how many models (default 9)")
  p.add_argument("--attempts", type=int, default=20, help="single: attempts per model (default 20)")
  p.add_argument("--consecutive-failures", type=int, default=3, help="clutter: stop after "
                 "this many failures in a row")
  p.add_argument("--tries-per-drop", type=int, default=1, help="single: attempts per placement, "
                 "each replanned on a fresh frame, until one succeeds (default 1, the paper's)")
  p.add_argument("--decomposition-cache", default="", help="cached convex decompositions "
                 "(default $GRASPJAX_DECOMPOSITION_CACHE, else ~/.cache/graspjax/decompositions)")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--friction", type=float, default=0.4, help="friction of every contact")
  p.add_argument("--out", required=True, help="output folder (protocol.json, protocol.md)")
  p.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
  _common.add_set_arg(p, "override a ProtocolConfig field (drop_radius, settle_time, "
                      "attempts_per_object, ...) or, prefixed sim., a SimConfig field "
                      "(sim.grip_force=30, sim.approach=grasp_width), or, prefixed detector., a "
                      "detector field")
  p.add_argument("--quiet", action="store_true", help="no per-attempt lines")
  p.set_defaults(func=run_protocol)


def run_protocol(args) -> int:
  from pathlib import Path

  from graspjax import config as config_lib, outputs
  from graspjax.data.frames import parse_wh
  from graspjax.data.graspnet import GraspNetDataset
  from data_tools import sim_protocols as protocols

  outputs.check_output_file(Path(args.out) / "protocol.json", "--out", args.overwrite)
  sim_sets = [o[len("sim."):] for o in args.overrides if o.startswith("sim.")]
  det_sets = [o[len("detector."):] for o in args.overrides if o.startswith("detector.")]
  own = [o for o in args.overrides if not o.startswith(("sim.", "detector."))]
  cfg = config_lib.apply_overrides(protocols.ProtocolConfig(
    seed=args.seed, objects=args.objects, attempts=args.attempts,
    consecutive_failures=args.consecutive_failures, tries_per_drop=args.tries_per_drop), own)
  sim_cfg = _common.sim_config(args.friction, sim_sets)
  dataset = GraspNetDataset(args.dataset, args.camera)
  scenes = _common.select_scenes(dataset, args.split, args.scenes, args.allow_partial_split)
  model_ids = _common.parse_scene_ids(args.model_ids) if args.model_ids else None
  detector = protocols.Detector(args.source, dataset, args.camera, args.checkpoint or None,
                                det_sets, parse_wh(args.image_wh), sim_cfg)

  def show(rec):
    where = f"model {rec['model_id']:03d} " if args.protocol == "single" else ""
    print(f"attempt {rec['attempt']:3d} {where}view {rec['view']:3d}: {rec['grasps']} grasp(s), "
          f"{rec['reason']} ({rec['seconds']:.1f} s)", flush=True)

  result = protocols.run_protocol(dataset, args.protocol, detector, scenes, cfg, sim_cfg,
                                  model_ids, args.out, None if args.quiet else show,
                                  args.decomposition_cache or None)
  print(result["markdown"])
  rate = result["attempts_per_second"] or 0
  print(f"{result['attempts']} attempt(s) in {result['seconds']:.0f} s ({rate:.2f} attempts/s); "
        f"wrote {Path(args.out) / 'protocol.json'}")
  return 0
