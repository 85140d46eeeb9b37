"""snake_suite: the wheeled snake of Bing et al. (IJCAI 2019) as a dm_control suite.

The repository keeps the design card's top-level folders (`models/`,
`agents/`); they install as `snake_suite.models` and `snake_suite.agents`
so that they never collide with unrelated PyPI packages named `models` or
`agents`.
"""

from setuptools import setup

setup(
    name='snake-suite',
    version='0.1.0',
    description='Energy-efficient slithering gaits for a wheeled snake robot: '
                'dm_control tasks, energy metrics, baselines and PPO.',
    long_description=open('README.md', encoding='utf-8').read(),
    long_description_content_type='text/markdown',
    python_requires='>=3.11',
    packages=['snake_suite', 'snake_suite.models', 'snake_suite.agents',
              'snake_suite.agents.ppo', 'snake_suite.physics',
              'snake_suite.tasks', 'snake_suite.protocol',
              'snake_suite.wrappers', 'snake_suite.visualisation',
              'snake_suite.experiments', 'snake_suite.benchmarks',
              'snake_suite.cli', 'snake_suite.utils'],
    package_dir={
        'snake_suite': 'snake_suite',
        'snake_suite.models': 'models',
        'snake_suite.agents': 'agents',
        'snake_suite.agents.ppo': 'agents/ppo',
    },
    package_data={'snake_suite': ['pretrained/*']},
    install_requires=[
        # Public composer API only: no module reads composer's private
        # state (tests/architecture_test.py), and the core's step is
        # checked against composer's own (tests/contracts_test.py). Tested
        # on 1.0.52 and 1.0.53; below 2, a major release may change it.
        'dm-control>=1.0.52,<2',
        'dm-env>=1.6',
        'mujoco>=4.0.1',  # what dm-control 1.0.52 needs.
        'numpy>=1.26',
        'torch>=2.2',
        # Rerun changes its Python API between minor releases (the
        # dataframe API of 0.41 is gone); tested up to 0.46.
        'rerun-sdk>=0.41,<0.47',
        'matplotlib>=3.8',
        'tqdm>=4.66',
        'optuna>=4.0',
        'greenlet>=3.0',
        'pandas>=2.0',
        # Bootstrap confidence intervals of the replicated protocol.
        'scipy>=1.11',
        # CMA-ES for the shaped-wave gait search (agents/wave_search.py).
        'cma>=3.3',
    ],
    extras_require={
        'test': ['pytest>=8', 'ruff>=0.6', 'gymnasium>=1.0', 'imageio>=2.30',
                 'imageio-ffmpeg>=0.5', 'ray>=2.9', 'stable-baselines3>=2.3',
                 'tensorboard>=2.14', 'mkdocs>=1.6', 'mkdocs-material>=9.5',
                 'mkdocstrings[python]>=0.26'],
        'ray': ['ray>=2.9'],
        'gym': ['gymnasium>=1.0'],
        # Gymnasium's RecordVideo also needs moviepy, left out here: it
        # caps pillow below 12, which would move the whole lock.
        'video': ['imageio>=2.30', 'imageio-ffmpeg>=0.5'],
        'tensorboard': ['tensorboard>=2.14'],
        'bench': ['stable-baselines3>=2.3', 'gymnasium>=1.0'],
        # The documentation site (mkdocs.yml); the tests build it strictly.
        'docs': ['mkdocs>=1.6', 'mkdocs-material>=9.5',
                 'mkdocstrings[python]>=0.26'],
    },
    entry_points={'console_scripts': ['snake-suite=snake_suite.cli:main']},
)
