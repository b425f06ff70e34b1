"""The results book: the canonical studies' queue (:mod:`experiments.book.queue`) and the
command that runs it, ``python -m experiments.book``."""
