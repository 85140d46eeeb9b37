"""The lock file pins everything, and the tests run under it."""

import ast
import importlib.metadata
import os
import pathlib
import re
import subprocess
import sys

import pytest
from numpy._core import _multiarray_umath as umath

from snake_suite.utils import versions

ROOT = pathlib.Path(__file__).resolve().parent.parent
LOCK = ROOT / 'requirements' / 'lock.txt'
PINS = ROOT / 'requirements' / 'cpu.txt'


def _pins(path: pathlib.Path) -> dict[str, str]:
  found = {}
  for line in path.read_text().splitlines():
    match = re.fullmatch(r'([A-Za-z0-9_.\-]+)==([^\s;]+)', line.strip())
    if match:
      found[match.group(1).lower().replace('_', '-')] = match.group(2)
  return found


def _setup_requirements() -> set[str]:
  """Every package setup.py names, install_requires and extras."""
  tree = ast.parse((ROOT / 'setup.py').read_text())
  names = set()
  for node in ast.walk(tree):
    if isinstance(node, ast.keyword) and node.arg in ('install_requires',
                                                      'extras_require'):
      for constant in ast.walk(node.value):
        if isinstance(constant, ast.Constant) and isinstance(
            constant.value, str) and re.match(r'[A-Za-z]', constant.value):
          name = re.split(r'[<>=!~ \[]', constant.value)[0]
          if node.arg == 'install_requires' or any(
              c in constant.value for c in '<>=~'):
            names.add(name.lower().replace('_', '-'))
  return names


def test_lock_pins_every_requirement_exactly():
  lock = _pins(LOCK)
  assert {'mujoco', 'dm-control', 'torch', 'scipy', 'pytest',
          'tensorboard'} <= _setup_requirements()
  missing = sorted(_setup_requirements() - set(lock))
  assert not missing, f'not pinned in {LOCK.name}: {missing}'


def test_lock_agrees_with_the_pins_it_was_compiled_from():
  lock = _pins(LOCK)
  for name, version in _pins(PINS).items():
    assert lock[name].split('+')[0] == version.split('+')[0], name


@pytest.mark.parametrize('name', ['mujoco', 'dm-control', 'numpy', 'torch',
                                  'scipy'])
def test_the_tests_run_under_the_lock(name):
  """The shipped figures are checked bit for bit, which holds only under
  the locked releases: install with `-c requirements/lock.txt`."""
  assert importlib.metadata.version(name) == _pins(LOCK)[name], (
      f'{name} {importlib.metadata.version(name)} is installed, the lock '
      f'says {_pins(LOCK)[name]}: install with -c requirements/lock.txt')


def test_citation_file_names_the_software_and_the_paper():
  import yaml
  citation = yaml.safe_load((ROOT / 'CITATION.cff').read_text())
  assert citation['cff-version'] == '1.2.0'
  setup = (ROOT / 'setup.py').read_text()
  assert f"version='{citation['version']}'" in setup
  paper = citation['references'][0]
  assert paper['year'] == 2019 and 'Slithering Gait' in paper['title']


def _simd_level(env: dict[str, str]) -> str:
  return subprocess.run(
      [sys.executable, '-c', 'from snake_suite.utils import versions; '
       'print(versions.simd_level())'], env={**os.environ, **env},
      capture_output=True, text=True, check=True).stdout.strip()


def test_the_recorded_simd_level_is_numpys_active_one():
  """numpy's kernels decide the last bits (utils/versions.py), so the level
  recorded is the one numpy runs, not the CPU's: with its AVX-512 kernels
  disabled an AVX-512 machine records 'avx2', like an AVX2 machine, and
  its artefacts are compared bit for bit with theirs."""
  native = _simd_level({})
  if umath.__cpu_features__.get('X86_V4'):
    assert native == 'avx512f'
  elif umath.__cpu_features__.get('X86_V3'):
    assert native == 'avx2'
  if umath.__cpu_features__.get('X86_V3'):
    assert _simd_level(versions.AVX2_KERNELS) == 'avx2'
