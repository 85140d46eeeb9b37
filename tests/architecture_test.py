"""One-way layering, kept by parsing every module's imports.

Layers, low to high (docs/architecture.md, "Architecture"); a module may import its own
layer and those below, never above:

  0  snake_suite.utils, snake_suite.models    files, timing; robot, arena
  1  snake_suite.physics                      energy, kinematics
  2  snake_suite.tasks, .suite, .core         tasks, the registry, the step
  3  snake_suite.protocol, .wrappers          evaluation, tables, envelope
  4  snake_suite.agents                       gaits, searches, PPO
  5  snake_suite.visualisation                figures, recording, replay, video
  6  snake_suite.experiments, .benchmarks     the paper's and the suite's
                                              results; speed benchmarks
  7  snake_suite.cli                          the command line

The rendering probe and tracking camera (`snake_suite.visualisation
.rendering`) import nothing of ours and sit at layer 0, so that the tasks'
head camera and the Gym adapters' render() ask the one probe.
"""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
# Source folder -> installed package (setup.py's package_dir).
FOLDERS = {'snake_suite': 'snake_suite', 'models': 'snake_suite.models',
           'agents': 'snake_suite.agents'}
# Every module's layer comes from its own entry or its subpackage's; the
# package root matches only itself, so a new subpackage or top-level module
# has no layer until it is given one here.
LAYERS = {
    'snake_suite.utils': 0, 'snake_suite.models': 0,
    # The rendering probe and camera: the tasks' head camera asks it too.
    'snake_suite.visualisation.rendering': 0,
    'snake_suite.physics': 1,
    # The core steps the tasks' copies; beside them, so that either may
    # import the other while the step moves into the core.
    'snake_suite.tasks': 2, 'snake_suite.suite': 2, 'snake_suite.core': 2,
    'snake_suite.protocol': 3, 'snake_suite.wrappers': 3,
    # The package root: lazy, but `snake_suite.evaluate` is the protocol's.
    'snake_suite': 3,
    'snake_suite.agents': 4,
    'snake_suite.visualisation': 5,
    'snake_suite.experiments': 6, 'snake_suite.benchmarks': 6,
    'snake_suite.cli': 7, 'snake_suite.__main__': 7,
}


def module_files(root: pathlib.Path = ROOT):
  """(dotted module name, path) of every source file under `root`."""
  for folder, package in FOLDERS.items():
    for path in sorted((root / folder).rglob('*.py')):
      parts = path.relative_to(root / folder).with_suffix('').parts
      if parts[-1] == '__init__':
        parts = parts[:-1]
      yield '.'.join((package, *parts)), path


def layer_of(module: str) -> int:
  """The layer of `module`'s own entry or its longest registered subpackage.

  Raises:
    KeyError: Neither is in LAYERS (the root `snake_suite` is no fallback).
  """
  if module in LAYERS:
    return LAYERS[module]
  parts = module.split('.')
  for end in range(len(parts) - 1, 1, -1):  # 'snake_suite.x' at the least.
    prefix = '.'.join(parts[:end])
    if prefix in LAYERS:
      return LAYERS[prefix]
  raise KeyError(f'{module} has no layer: give it (or its subpackage) one '
                 'in LAYERS')


def imported_modules(path: pathlib.Path, module: str,
                     known: frozenset[str] | None = None):
  """Our modules imported anywhere in the file (functions included).

  `from P import N` counts as importing the module P.N where that is one of
  `known` (default: every module of the repository), else as P: so
  `from snake_suite import suite` imports `snake_suite.suite`, and only
  `from snake_suite import evaluate` reaches the root's re-export.
  """
  known = KNOWN if known is None else known
  tree = ast.parse(path.read_text(), str(path))
  package = module if path.name == '__init__.py' else module.rpartition(
      '.')[0]
  for node in ast.walk(tree):
    if isinstance(node, ast.Import):
      names = [alias.name for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
      base = node.module or ''
      if node.level:
        base = '.'.join(package.split('.')[:len(package.split('.')) -
                                          node.level + 1] + ([base] if base
                                                             else []))
      names = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in known
               else base for alias in node.names]
    else:
      continue
    for name in names:
      if name == 'snake_suite' or name.startswith('snake_suite.'):
        yield node.lineno, name


MODULES = list(module_files())
KNOWN = frozenset(m for m, _ in MODULES)


def test_every_module_has_a_layer():
  for module, _ in MODULES:
    layer_of(module)


@pytest.mark.parametrize('module,path', MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_down_or_sideways(module, path):
  own = layer_of(module)
  upward = [(line, name, layer_of(name))
            for line, name in imported_modules(path, module)
            if layer_of(name) > own]
  assert not upward, (
      f'{module} (layer {own}) imports higher layers: '
      + ', '.join(f'{n} (layer {k}) at line {line}' for line, n, k in upward))


def test_no_module_is_imported_under_an_alias():
  """One obvious name per concept: `from x import snake as snake_task` is a
  sign of two modules with one name."""
  aliased = []
  for module, path in MODULES + [(p.stem, p) for p in (
      ROOT / 'tests').glob('*.py')]:
    for node in ast.walk(ast.parse(path.read_text())):
      if isinstance(node, ast.ImportFrom) and (node.module or '').startswith(
          'snake_suite'):
        aliased += [f'{module}: {node.module}.{a.name} as {a.asname}'
                    for a in node.names if a.asname]
  assert not aliased, aliased


def test_the_layer_test_catches_an_upward_import(tmp_path):
  bad = tmp_path / 'bad.py'
  bad.write_text('def f():\n  from snake_suite.cli import main\n')
  names = [n for _, n in imported_modules(bad, 'snake_suite.physics.bad')]
  assert names == ['snake_suite.cli']
  assert max(layer_of(n) for n in names) > layer_of('snake_suite.physics')


def test_the_root_lends_no_layer(tmp_path):
  """A new top-level module or subpackage is refused until it has a layer:
  the root's entry is its own, not a fallback for everything below it."""
  assert layer_of('snake_suite') == LAYERS['snake_suite']
  (tmp_path / 'snake_suite' / 'newpackage').mkdir(parents=True)
  (tmp_path / 'snake_suite' / 'newmodule.py').write_text('')
  (tmp_path / 'snake_suite' / 'newpackage' / '__init__.py').write_text('')
  found = [m for m, _ in module_files(tmp_path)]
  assert found == ['snake_suite.newmodule', 'snake_suite.newpackage']
  for module in found:
    with pytest.raises(KeyError, match='has no layer'):
      layer_of(module)


def test_only_the_root_re_export_counts_as_importing_the_root(tmp_path):
  user = tmp_path / 'user.py'
  user.write_text('from snake_suite import evaluate, suite\n'
                  'import snake_suite.utils.fileio\n')
  names = [n for _, n in imported_modules(user, 'snake_suite.tasks.user')]
  assert names == ['snake_suite', 'snake_suite.suite',
                   'snake_suite.utils.fileio']


def _modules_after(code: str) -> set[str]:
  """sys.modules of a fresh interpreter after running `code`."""
  result = subprocess.run(
      [sys.executable, '-c',
       code + '\nimport sys\nprint(" ".join(sorted(sys.modules)))'],
      capture_output=True, text=True, check=True, timeout=120)
  return set(result.stdout.splitlines()[-1].split())


def _of(modules: set[str], package: str) -> list[str]:
  return sorted(m for m in modules if m.split('.')[0] == package)


def test_importing_utils_loads_no_dm_control():
  """The package root is lazy: `snake_suite.evaluate` is imported on use."""
  modules = _modules_after('import snake_suite.utils')
  assert 'snake_suite.utils' in modules
  for heavy in ('dm_control', 'mujoco', 'pandas'):
    assert not _of(modules, heavy), heavy
  assert not [m for m in modules if m.startswith('snake_suite.protocol')]
  modules = _modules_after('import snake_suite\nsnake_suite.evaluate')
  assert 'snake_suite.protocol.evaluation' in modules
  assert _of(modules, 'dm_control')  # the check above can fail.


def test_the_help_loads_no_mujoco():
  """`python -m snake_suite --help` lists the commands from a table."""
  result = subprocess.run(
      [sys.executable, '-X', 'importtime', '-m', 'snake_suite', '--help'],
      capture_output=True, text=True, timeout=120)
  assert result.returncode == 0, result.stderr[-2000:]
  assert 'grid-search' in result.stdout  # the command list was printed.
  imported = {line.rpartition('|')[2].strip()
              for line in result.stderr.splitlines()
              if line.startswith('import time:')}
  assert {'snake_suite.cli', 'argparse'} <= imported
  for heavy in ('mujoco', 'dm_control', 'numpy'):
    assert not _of(imported, heavy), heavy


PUBLIC = ('snake_suite', 'snake_suite.suite', 'snake_suite.tasks.snake',
          'snake_suite.protocol.evaluation', 'snake_suite.protocol.tables',
          'snake_suite.protocol.envelope', 'snake_suite.physics.energy',
          'snake_suite.agents.gait', 'snake_suite.agents.controllers',
          'snake_suite.agents.ppo', 'snake_suite.models.robot',
          'snake_suite.visualisation.recording')


@pytest.mark.parametrize('name', PUBLIC)
def test_public_modules_declare_what_they_export(name):
  import importlib
  module = importlib.import_module(name)
  missing = [n for n in module.__all__ if not hasattr(module, n)]
  assert module.__all__ and not missing, missing


def test_setup_installs_every_package():
  """A non-editable install only gets the packages setup.py lists."""
  setup = ast.parse((ROOT / 'setup.py').read_text())
  call = next(n for n in ast.walk(setup) if isinstance(n, ast.Call)
              and getattr(n.func, 'id', '') == 'setup')
  listed = set(ast.literal_eval(next(
      k.value for k in call.keywords if k.arg == 'packages')))
  found = {module for module, path in MODULES if path.name == '__init__.py'}
  assert found == listed, (found ^ listed)


# composer.Environment's private state. No module reads or writes it, not
# even `SnakeEnvironment` (a composer.Environment): the core steps the
# registered tasks and composer's own `step` the others.
COMPOSER_PRIVATE = frozenset({'_hooks', '_observation_updater',
                              '_reset_next_step', '_n_sub_steps', '_physics',
                              '_task'})


def composer_private_uses(path: pathlib.Path):
  """(line, attribute) of every read or write of composer's private state."""
  tree = ast.parse(path.read_text(), str(path))
  for node in ast.walk(tree):
    if isinstance(node, ast.Attribute) and node.attr in COMPOSER_PRIVATE:
      yield node.lineno, node.attr


@pytest.mark.parametrize('module,path', MODULES)
def test_no_module_touches_composers_state(module, path):
  uses = list(composer_private_uses(path))
  assert not uses, f'{module} uses composer private state at {uses}'


def test_the_composer_state_check_sees_a_use(tmp_path):
  path = tmp_path / 'resume.py'
  path.write_text('def f(env):\n  env._hooks._episode_step_count = 0\n')
  assert list(composer_private_uses(path)) == [(2, '_hooks')]
