"""snake_suite: the wheeled snake of Bing et al. (IJCAI 2019) as a dm_control suite.

    from snake_suite import suite
    env = suite.load('snake', 'track_velocity', task_kwargs={'target_velocity': 0.15})

`suite` mirrors `dm_control.suite`: `load`, `ALL_TASKS`, `BENCHMARKING`,
`TASKS_BY_DOMAIN`.

The package root is lazy (PEP 562): `snake_suite.evaluate` and
`snake_suite.EvalResult` import the evaluation protocol (dm_control, pandas)
on first use, so that `import snake_suite.utils` or `snake-suite --help`
pays only for what it uses.
"""

from __future__ import annotations

import os as _os

# dm_control picks an OpenGL backend on import and, with none set, tries
# GLFW, which warns on a machine without a display. Rendering is optional
# here, so default to headless EGL; an explicit MUJOCO_GL still wins. This
# runs before any submodule can import dm_control, because importing a
# submodule imports this package first.
_os.environ.setdefault('MUJOCO_GL', 'egl')

__version__ = '0.1.0'

# Names of the evaluation protocol, loaded on first attribute access.
_EVALUATION_NAMES = ('EvalResult', 'evaluate')

__all__ = ['EvalResult', 'evaluate', '__version__']


def __getattr__(name: str) -> object:
  """`snake_suite.evaluate` and `snake_suite.EvalResult`, imported now."""
  if name in _EVALUATION_NAMES:
    # Deliberately local: this import is the point of the lazy root.
    from snake_suite.protocol import evaluation
    value = getattr(evaluation, name)
    globals()[name] = value  # later lookups skip __getattr__.
    return value
  raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__() -> list[str]:
  return sorted(set(globals()) | set(_EVALUATION_NAMES))
