"""From an Angle-View Heatmap to 7-DoF grasps, using the depth image only.

* :mod:`graspjax.search.fas`: the Fast Analytic Search (the hard search, its config and
  gripper geometry, the candidate neighbourhoods, cell depths).
* :mod:`graspjax.search.occlusion`: the occlusion model (space hidden behind observed depth).
* :mod:`graspjax.search.soft`: the soft, differentiable search.
* :mod:`graspjax.search.released`: the search the authors' code ships (an ablation).
* :mod:`graspjax.search.detector`: AVH -> candidates -> search -> grasp NMS.
"""
