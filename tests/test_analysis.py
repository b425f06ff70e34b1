"""``python -m experiments.analysis``: one entry per analysis tool, each with a working --help.

Real runs of the tools are in tests/test_plot_training.py (plot_training),
tests/test_sweep_difference.py (paired_difference, outcomes) and tests/test_sim_cli.py
(sim_rank, sim_agreement)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # xdist workers need not start in the repository root
  sys.path.insert(0, str(ROOT))

from experiments import analysis  # noqa: E402
from experiments.analysis import __main__ as dispatcher  # noqa: E402


def test_every_tool_module_is_listed_once_with_a_description():
  folder = ROOT / "experiments" / "analysis"
  modules = sorted(p.stem for p in folder.glob("*.py") if not p.stem.startswith("_"))
  assert modules == sorted(analysis.TOOLS)
  assert all(len(what) > 20 for what in analysis.TOOLS.values())
  proc = subprocess.run([sys.executable, "-m", "experiments.analysis"], capture_output=True,
                        text=True, cwd=ROOT, timeout=60, check=False)
  assert proc.returncode == 0, proc.stderr
  for name, what in analysis.TOOLS.items():
    assert f"{name}  " in proc.stdout and what in proc.stdout


@pytest.mark.parametrize("name", sorted(analysis.TOOLS))
def test_each_tool_prints_its_help_under_the_dispatcher_name(name, capsys, monkeypatch):
  monkeypatch.setattr(sys, "argv", list(sys.argv))  # the dispatcher renames argv[0]
  with pytest.raises(SystemExit) as e:
    dispatcher.main([name, "--help"])
  assert e.value.code == 0
  out = capsys.readouterr().out
  assert out.startswith(f"usage: python -m experiments.analysis {name}")
  assert "--help" in out and len(out.splitlines()) > 3


def test_unknown_tool_is_refused_with_the_list(capsys):
  assert dispatcher.main(["paired_differences"]) == 2
  err = capsys.readouterr().err
  assert "unknown tool 'paired_differences'" in err and "paired_difference" in err
