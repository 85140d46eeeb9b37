"""The `snake-suite` shell: smoke runs with tiny budgets, clear errors."""

import subprocess
import sys

import pytest

from snake_suite import cli


def test_demo_prints_speed_and_power(capsys):
  assert cli.main(['demo', '--steps', '20']) == 0
  out = capsys.readouterr().out
  assert 'velocity_mps' in out and 'power_w' in out


def test_bench_env_runs_and_reports_the_ratio(capsys):
  assert cli.main(['bench', 'env', '--steps', '20', '--rounds', '1']) == 0
  out = capsys.readouterr().out
  assert 'ratio env / raw' in out and "core / composer's loop" in out


def test_bad_flag_value_exits_2_naming_the_flag(capsys):
  with pytest.raises(SystemExit) as exit_info:
    cli.main(['bench', 'env', '--steps', '0'])
  assert exit_info.value.code == 2
  err = capsys.readouterr().err
  assert '--steps' in err and 'must be >= 1' in err


def test_unknown_command_exits_2_with_usage(capsys):
  with pytest.raises(SystemExit) as exit_info:
    cli.main(['fly'])
  assert exit_info.value.code == 2
  assert "invalid choice: 'fly'" in capsys.readouterr().err


def test_every_command_has_a_module_with_arguments_and_run():
  for name in cli.COMMANDS:
    module = cli.command_module(name)
    assert callable(module.add_arguments) and callable(module.run), name
    parser = cli.build_parser(name)  # the arguments define without error.
    with pytest.raises(SystemExit) as exit_info:
      parser.parse_args([name, '--help'])
    assert exit_info.value.code == 0


def _modules_loaded_by(argv) -> set[str]:
  code = ('import sys\nfrom snake_suite import cli\ntry:\n'
          f'  cli.main({argv!r})\nexcept SystemExit:\n  pass\n'
          'print(" ".join(sorted(sys.modules)))')
  result = subprocess.run([sys.executable, '-c', code], capture_output=True,
                          text=True, check=True, timeout=120)
  return set(result.stdout.split())


def test_commands_import_only_what_they_use():
  demo = _modules_loaded_by(['demo', '--help'])
  assert 'snake_suite.cli.demo' in demo
  for heavy in ('torch', 'rerun', 'matplotlib', 'optuna',
                'snake_suite.cli.train'):
    assert heavy not in demo, heavy
  top = _modules_loaded_by(['--help'])
  assert not any(m.startswith('snake_suite.cli.') for m in top)
  assert 'torch' in _modules_loaded_by(['train', '--help'])


def test_an_expected_failure_is_one_line_and_exit_2(tmp_path, capsys):
  missing = tmp_path / 'missing.csv'
  assert cli.main(['figure4', '--grid', str(missing), '--out',
                   str(tmp_path / 'f')]) == 2
  err = capsys.readouterr().err
  assert err.startswith('snake-suite: error: figure4:') and str(missing) in err
  assert 'Traceback' not in err and len(err.strip().splitlines()) == 1


def test_a_bug_keeps_its_traceback_and_asks_for_a_report(monkeypatch,
                                                         capsys):
  from snake_suite.cli import demo

  def broken(*args, **kwargs):
    raise ZeroDivisionError('a bug')
  monkeypatch.setattr(demo, 'run_demo', broken)
  assert cli.main(['demo', '--steps', '20']) == 1
  err = capsys.readouterr().err
  assert 'Traceback' in err and 'ZeroDivisionError' in err
  assert cli.REPORT_LINE in err
