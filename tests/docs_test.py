"""The docs site builds strictly, its examples run as written, and every
documentation section the code cites exists.

A citation names a page and one of its headings exactly, in one of two
forms that grep finds: `README, "Tasks"` for the README and
`docs/tasks.md, "Robustness variants"` for a docs page (inline code marks
in a heading are ignored: `Energy metrics` cites
"Energy metrics (`snake_suite.physics.energy`)" as "Energy metrics
(snake_suite.physics.energy)").
"""

import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

from snake_suite import cli, suite
from snake_suite.agents import controllers

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'
README = ROOT / 'README.md'
ARCHITECTURE = DOCS / 'architecture.md'
# Where code may cite documentation: the library, the design card's
# folders, the examples and the tests.
CITING_FOLDERS = ('snake_suite', 'agents', 'models', 'examples', 'tests')
CITATION = re.compile(r'(README|docs/[\w.-]+\.md), ((?:"[^"\n]+"(?:, )?)+)')
# Any mention of the README in code must be a citation or its file name,
# so that a loose "see the README" cannot hide a section that moved.
LOOSE_README = re.compile(r'README(?!\.md|, ")')
# The README's own tests name it as a file throughout.
LOOSE_EXEMPT = ('readme_test.py', 'docs_test.py')


def headings(path: pathlib.Path) -> set[str]:
  """The heading texts of a markdown file, outside fenced code blocks,
  with inline code marks removed."""
  found, fenced = set(), False
  for line in path.read_text().splitlines():
    if line.startswith('```'):
      fenced = not fenced
    elif not fenced and (match := re.match(r'#{1,6} (.+?)\s*#*$', line)):
      found.add(match.group(1).replace('`', ''))
  return found


def _joined(text: str) -> str:
  """Source text with comment and docstring line breaks joined, so that a
  citation wrapped over two lines reads as one."""
  return re.sub(r'\s*\n\s*(?:#\s*)?', ' ', text)


def citations(text: str) -> list[tuple[str, str]]:
  """(page, heading) for every citation in a source text."""
  found = []
  for page, quoted in CITATION.findall(_joined(text)):
    for heading in re.findall(r'"([^"]+)"', quoted):
      found.append((page, heading.replace('`', '')))
  return found


def missing_sections(text: str) -> list[tuple[str, str]]:
  """The citations in `text` whose page or heading does not exist."""
  missing = []
  for page, heading in citations(text):
    path = README if page == 'README' else ROOT / page
    if not path.is_file() or heading not in headings(path):
      missing.append((page, heading))
  return missing


def _citing_files() -> list[pathlib.Path]:
  files = [path for folder in CITING_FOLDERS
           for path in sorted((ROOT / folder).rglob('*.py'))]
  return [path for path in files if path != pathlib.Path(__file__)]


def test_every_cited_section_exists():
  missing, loose = {}, {}
  for path in _citing_files():
    text = path.read_text()
    if found := missing_sections(text):
      missing[str(path.relative_to(ROOT))] = found
    if path.name in LOOSE_EXEMPT:
      continue
    if found := LOOSE_README.findall(_joined(text)):
      loose[str(path.relative_to(ROOT))] = len(found)
  assert not missing, f'cited sections that do not exist: {missing}'
  assert not loose, ('README mentioned without a section, cite it as '
                     f'README, "Heading": {loose}')


def test_the_citation_check_finds_what_it_should():
  """The check is not vacuous: the code cites sections, and a citation
  of a missing section or page, wrapped or not, is reported."""
  cited = [c for path in _citing_files() for c in citations(path.read_text())]
  assert ('docs/energy.md', 'The power floor') in cited
  assert ('docs/tasks.md', 'Robustness variants') in cited
  assert len(cited) >= 10
  text = ('# the floor (docs/energy.md, "The power ceiling") and\n'
          '# (docs/nowhere.md, "Speed"); (README, "Quick\n# start") holds')
  assert missing_sections(text) == [('docs/energy.md', 'The power ceiling'),
                                    ('docs/nowhere.md', 'Speed')]
  assert LOOSE_README.findall("see the README's table") == ['README']
  assert not LOOSE_README.findall('README.md and README, "Tasks"')


def test_docs_site_builds_strictly(tmp_path):
  """`mkdocs build --strict`: a broken link or anchor, a page left out of
  the nav, a missing snippet or an API module that cannot be found fails
  the build (mkdocs.yml, `validation`)."""
  env = dict(os.environ, NO_MKDOCS_2_WARNING='1')
  result = subprocess.run(
      [sys.executable, '-m', 'mkdocs', 'build', '--strict', '--config-file',
       str(ROOT / 'mkdocs.yml'), '--site-dir', str(tmp_path / 'site')],
      cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
  assert result.returncode == 0, result.stderr[-3000:]
  index = (tmp_path / 'site' / 'index.html').read_text()
  # The home page includes the README's quick start and task table.
  assert 'snake/follow_zigzag' in index and 'GaitEquation' in index
  api = (tmp_path / 'site' / 'api' / 'index.html').read_text()
  for module in ('snake_suite.suite', 'snake_suite.tasks.snake',
                 'snake_suite.protocol.evaluation',
                 'snake_suite.agents.controllers',
                 'snake_suite.agents.ppo.train'):
    assert f'id="{module}"' in api or module in api, module


def test_every_page_is_in_the_nav():
  nav = (ROOT / 'mkdocs.yml').read_text()
  for page in sorted(DOCS.glob('*.md')):
    assert f': {page.name}' in nav, f'{page.name} is not in mkdocs.yml nav'


def block(marker: str) -> str:
  """The first python block after `<!-- marker: ... -->` in
  docs/architecture.md."""
  text = ARCHITECTURE.read_text()
  start = text.index(f'<!-- {marker}:')
  match = re.compile(r'```python\n(.*?)```', re.S).search(text, start)
  return match.group(1)


def test_sections_are_short():
  for marker in ('adding-a-task', 'adding-a-controller'):
    assert len(block(marker).strip().splitlines()) <= 20, marker


def test_adding_a_task_as_written():
  namespace = {}
  try:
    exec(compile(block('adding-a-task'), 'docs:adding-a-task', 'exec'),
         namespace)
    env = namespace['env']
    timestep = env.reset()
    assert env.task.target_velocity == pytest.approx(0.2)
    for _ in range(env.task.episode_steps // 2 + 1):
      timestep = env.step(np.zeros(env.action_spec().shape))
    assert env.task.target_velocity == pytest.approx(0.1)
    assert timestep.observation['target_velocity'] == pytest.approx(0.1)
    assert ('my_snake', 'slow_down') in suite.registered_tasks()
    with pytest.raises(ValueError, match='wheel_radiuz'):
      suite.load('my_snake', 'slow_down', task_kwargs={'wheel_radiuz': 1})
  finally:
    suite.unregister_domain('my_snake')


def test_adding_a_controller_as_written(tmp_path, monkeypatch, capsys):
  source = block('adding-a-controller')
  path = tmp_path / source.splitlines()[0].lstrip('# ').strip()
  path.parent.mkdir(parents=True)
  (path.parent / '__init__.py').write_text('')
  path.write_text(source)
  monkeypatch.syspath_prepend(str(tmp_path))
  try:
    policy = controllers.resolve('mylab.still:policy').make()
    env = suite.load('snake', 'track_velocity', task_kwargs={'random': 0})
    np.testing.assert_array_equal(policy(env.reset()), np.zeros(8))
    out = tmp_path / 'runs' / 'still'
    assert cli.main(['evaluate', 'mylab.still:policy', '--out', str(out),
                     '--targets', '0.05']) == 0
    assert (out / 'ppo_results.csv').exists()
    assert cli.main(['replay', '--controller', 'mylab.still:policy',
                     '--steps', '5', '--save', str(tmp_path / 'still.rrd')
                     ]) == 0
    assert 'still.rrd' in capsys.readouterr().out
  finally:
    for name in ('mylab', 'mylab.still'):
      sys.modules.pop(name, None)
