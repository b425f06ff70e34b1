"""What every trainer shares: the one training loop (:mod:`graspjax.training.loop`), data
parallelism over a ('data',) mesh (:mod:`graspjax.training.mesh`) and checkpoints
(:mod:`graspjax.training.checkpoint`)."""
