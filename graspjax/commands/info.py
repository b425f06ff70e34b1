"""``graspjax info``: versions of graspjax and its dependencies, and the JAX devices."""

from __future__ import annotations


def register(sub) -> None:
  p = sub.add_parser("info", help="print versions and JAX devices")
  p.set_defaults(func=run)


def run(args) -> int:
  import jax

  from graspjax import outputs

  env = outputs.environment()
  print(f"graspjax {env['graspjax']}  python {env['python']}  {env['machine']}  "
        f"{env['cpu']} ({env['cpu_count']} CPUs; {' '.join(env['cpu_features'])})")
  for name, version in env["packages"].items():
    print(f"  {name:24s} {version or 'not installed'}")
  print(f"JAX backend: {env['jax_backend']}  processes: {jax.process_count()}")
  for d in jax.devices():
    print(f"  {d.id}: {d.platform} {d.device_kind}")
  return 0
