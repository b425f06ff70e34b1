"""The Angle-View Net: the paper's RGB network and everything that trains it.

* :mod:`graspjax.avn.network`: the network (Flax; ``init`` / ``apply``), :class:`AVNConfig`.
* :mod:`graspjax.avn.labels`: the ground-truth Angle-View Heatmap, rasterised on device
  from compact grasp tables (:class:`LabelConfig`, :class:`GraspTable`).
* :mod:`graspjax.avn.losses`: the AVH losses (the paper's L2, BCE, focal).
* :mod:`graspjax.avn.trainer`: the AVN trainer (:class:`TrainConfig`, the train step).
* :mod:`graspjax.avn.softfas_trainer`: fine-tuning through the soft search.
"""
