"""snake_suite: the wheeled snake of Bing et al. (IJCAI 2019) as a dm_control suite.

    from snake_suite import suite
    env = suite.load('snake', 'track_velocity', task_kwargs={'target_velocity': 0.15})

`suite` mirrors `dm_control.suite`: `load`, `ALL_TASKS`, `BENCHMARKING`,
`TASKS_BY_DOMAIN`.
"""

import os as _os

# dm_control picks an OpenGL backend on import and, with none set, tries
# GLFW, which warns on a machine without a display. Rendering is optional
# here, so default to headless EGL; an explicit MUJOCO_GL still wins.
_os.environ.setdefault('MUJOCO_GL', 'egl')

__version__ = '0.1.0'

# The shared evaluation protocol, as `snake_suite.evaluate(policy, ...)`.
from snake_suite.protocol.evaluation import EvalResult, evaluate

__all__ = ['EvalResult', 'evaluate', '__version__']
