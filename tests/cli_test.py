"""The `snake-suite` shell: smoke runs with tiny budgets, clear errors."""

import pytest

from snake_suite import cli


def test_demo_prints_speed_and_power(capsys):
  assert cli.main(['demo', '--steps', '20']) == 0
  out = capsys.readouterr().out
  assert 'velocity_mps' in out and 'power_w' in out


def test_bench_runs_and_reports_the_ratio(capsys):
  assert cli.main(['bench', '--steps', '20', '--rounds', '1']) == 0
  assert 'ratio env / raw' in capsys.readouterr().out


def test_bad_budget_is_a_clear_error(capsys):
  assert cli.main(['bench', '--steps', '0']) == 2
  assert '--steps' in capsys.readouterr().err


def test_unknown_command_exits_with_usage():
  with pytest.raises(SystemExit):
    cli.main(['fly'])
