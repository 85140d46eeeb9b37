"""One-way layering, kept by parsing every module's imports.

Layers, low to high (docs/architecture.md, "Architecture"); a module may import its own
layer and those below, never above:

  0  snake_suite.utils, snake_suite.models    files, timing; robot, arena
  1  snake_suite.physics                      energy, kinematics
  2  snake_suite.tasks, snake_suite.suite     tasks and the registry
  3  snake_suite.protocol, .wrappers          evaluation, tables, envelope
  4  snake_suite.agents                       gaits, searches, PPO
  5  snake_suite.reporting, .benchmarks       figures, recording, report
  6  snake_suite.cli                          the command line
"""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
# Source folder -> installed package (setup.py's package_dir).
FOLDERS = {'snake_suite': 'snake_suite', 'models': 'snake_suite.models',
           'agents': 'snake_suite.agents'}
LAYERS = {
    'snake_suite.utils': 0, 'snake_suite.models': 0,
    'snake_suite.physics': 1,
    'snake_suite.tasks': 2, 'snake_suite.suite': 2,
    'snake_suite.protocol': 3, 'snake_suite.wrappers': 3,
    'snake_suite': 3,  # the package __init__: `snake_suite.evaluate`.
    'snake_suite.agents': 4,
    'snake_suite.reporting': 5, 'snake_suite.benchmarks': 5,
    'snake_suite.cli': 6, 'snake_suite.__main__': 6,
}


def module_files():
  for folder, package in FOLDERS.items():
    for path in sorted((ROOT / folder).rglob('*.py')):
      parts = path.relative_to(ROOT / folder).with_suffix('').parts
      if parts[-1] == '__init__':
        parts = parts[:-1]
      yield '.'.join((package, *parts)), path


def layer_of(module: str) -> int:
  """The layer of the longest registered prefix of `module`."""
  parts = module.split('.')
  for end in range(len(parts), 0, -1):
    prefix = '.'.join(parts[:end])
    if prefix in LAYERS:
      return LAYERS[prefix]
  raise KeyError(module)


def imported_modules(path: pathlib.Path, module: str):
  """Our modules imported anywhere in the file (functions included)."""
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
      names = [f'{base}.{alias.name}' for alias in node.names] + [base]
    else:
      continue
    for name in names:
      if name == 'snake_suite' or name.startswith('snake_suite.'):
        yield node.lineno, name


MODULES = list(module_files())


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
  assert 'snake_suite.cli.main' in names
  assert max(layer_of(n) for n in names) > layer_of('snake_suite.physics')


PUBLIC = ('snake_suite', 'snake_suite.suite', 'snake_suite.tasks.snake',
          'snake_suite.protocol.evaluation', 'snake_suite.protocol.tables',
          'snake_suite.protocol.envelope', 'snake_suite.physics.energy',
          'snake_suite.agents.gait', 'snake_suite.agents.controllers',
          'snake_suite.agents.ppo', 'snake_suite.models.robot',
          'snake_suite.reporting.recording')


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
