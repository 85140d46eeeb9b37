"""The README, the front door: its two commands are the ones CI runs, its
tables are what the registry and the shipped artefacts say, and its links
into docs/ resolve. (Its examples of adding a task or a controller moved to
docs/architecture.md: tests/docs_test.py runs them.)"""

import pathlib
import re

import pandas as pd
import pytest

from snake_suite import suite

ROOT = pathlib.Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
PRETRAINED = ROOT / 'snake_suite' / 'pretrained'
# The main job, byte for byte: set up under the lock and reproduce.
MAIN_JOB = ('python3.11 -m venv .venv && .venv/bin/pip install -q -c '
            'requirements/lock.txt -c requirements/cpu.txt . && '
            '.venv/bin/snake-suite reproduce')


def _section(heading: str) -> str:
  text = README.read_text()
  start = text.index(f'\n## {heading}\n')
  end = text.find('\n## ', start + 1)
  return text[start:end if end >= 0 else None]


def _commands() -> list[str]:
  """The command lines of the bash block under "Two commands"."""
  block = re.search(r'```bash\n(.*?)```', _section('Two commands'), re.S)
  return [line for line in block.group(1).splitlines()
          if line.strip() and not line.startswith('#')]


def test_the_two_commands_are_the_main_job_and_what_ci_runs():
  main_job, tests = _commands()
  assert main_job == MAIN_JOB
  ci = (ROOT / '.ci' / 'run').read_text().strip().splitlines()[-1]
  assert tests == ci, 'the README test command is not .ci/run\'s'


def test_readme_is_the_front_door():
  """About 200 lines; the rest lives in docs/ (issue 21, item 6)."""
  assert len(README.read_text().splitlines()) <= 250


def test_readme_links_into_docs_resolve():
  links = re.findall(r'\]\((docs/[^)#]+)(?:#[^)]*)?\)', README.read_text())
  assert len(links) >= 10
  for link in links:
    assert (ROOT / link).exists(), link


def test_the_task_table_is_the_registry_s():
  """The README's task table is what `snake-suite list` prints, row for row
  (a task added without a README row, or a stale size, fails here)."""
  assert suite.format_task_table() in README.read_text()


def _rows(section: str, first_cell: str) -> list[list[str]]:
  return [[cell.strip() for cell in line.strip('|').split('|')]
          for line in _section(section).splitlines()
          if line.startswith(f'| {first_cell}')]


def test_the_seeds_table_is_the_shipped_replicated_run():
  shipped = pd.read_csv(PRETRAINED / 'replicated_seeds.csv')
  shipped = shipped[shipped.scale == 'true'].set_index('policy')
  rows = {row[0].split()[1]: row for row in _rows('Results', 'seed ')}
  assert sorted(rows) == ['1', '2', '3']
  for seed, row in rows.items():
    figure = shipped.loc[f'seed{seed}']
    assert row[1] == (f'{figure.saving_pct:.1f} [{figure.saving_pct_ci_low:.1f},'
                      f' {figure.saving_pct_ci_high:.1f}] %'), seed
    assert int(row[2].split(' / ')[0]) == figure.targets_below_envelope
  across = _rows('Results', 'across the 3 seeds')[0][1]
  mean = shipped.loc['across seeds: mean', 'saving_pct']
  assert across.startswith(f'mean {mean:.1f} %')


def test_the_claims_table_is_the_shipped_replicated_run():
  shipped = pd.read_csv(PRETRAINED / 'replicated_claims.csv')
  rows = _rows('Results', 'PPO ')
  assert len(rows) == len(shipped) == 5
  for row, (_, claim) in zip(rows, shipped.iterrows()):
    assert row[0].replace('–', '-') == claim.claim
    assert row[1] == claim.scale
    assert row[4] == f'{claim.holds} / {claim.fails} / {claim.undecided}'
    # The figure and its interval as shipped, or the count, with the
    # README's note beside it.
    number = re.search(r'-?[\d.]+ \[-?[\d.]+, -?[\d.]+\]', claim.ours)
    assert (number.group(0) if number else claim.ours) in row[3], row


@pytest.mark.parametrize('marker', ['quick-start', 'tasks', 'controllers',
                                    'results', 'two-commands'])
def test_sections_the_docs_site_includes_are_marked(marker):
  """docs/ includes these README sections by their snippet markers; an
  unmatched marker would include nothing."""
  text = README.read_text()
  start = text.index(f'<!-- --8<-- [start:{marker}] -->')
  assert start < text.index(f'<!-- --8<-- [end:{marker}] -->')
  included = ''.join((ROOT / 'docs' / name).read_text()
                     for name in ('index.md', 'tasks.md', 'reproduction.md'))
  assert f'--8<-- "README.md:{marker}"' in included


def test_the_controller_table_names_specs_that_resolve():
  """Every kind of spec has a row, and every concrete spec the table names
  resolves to a controller (placeholders, in capitals or
  `module:attribute`, are left out)."""
  from snake_suite.agents import controllers
  section = _section('Controllers')
  for kind in controllers.KINDS:
    assert f'| `{kind}:' in section, kind
  concrete = [spec for spec in re.findall(r'`([\w.]+:[\w.:]+)`', section)
              if not re.search(r'[A-Z]{2}', spec)
              and spec != 'module:attribute']
  steering = 'snake_suite.agents.steering'
  concrete += [f'{steering}{name}' for name in
               re.findall(r'`(:\w+)`', section)]
  assert len(concrete) >= 9, concrete
  for spec in concrete:
    assert controllers.resolve(spec).make() is not None, spec
