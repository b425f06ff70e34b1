"""The sweep's error type (its own module, so that :mod:`.noise` and :mod:`.schema` share it
without importing each other)."""


class SweepError(RuntimeError):
  """A study config is inconsistent or a stage failed."""
