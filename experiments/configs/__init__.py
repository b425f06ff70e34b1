"""Train configs (``train_*.py``) and study configs (``study_*.py``), one ``get_config(arg)`` each.

Pass them by path: ``graspjax train --config experiments/configs/train_tiny.py``,
``graspjax sweep experiments/configs/study_main.py:small``. The folder is a package, so a
config imports another normally (``from experiments.configs import study_common``);
:func:`graspjax.config.load_config` imports a file of it under its package name.
"""
