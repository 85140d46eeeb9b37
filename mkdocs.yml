# The documentation site: `mkdocs serve`, or `mkdocs build --strict`
# (tests/docs_test.py builds it so, and fails on a broken link or nav).
# Install with `pip install -c requirements/lock.txt -e ".[docs]"`.
site_name: snake_suite
site_description: >-
  The wheeled snake robot of Bing et al. (IJCAI 2019) as a dm_control-style
  task suite: tasks, energy metrics, gait baselines, PPO, a replicated
  evaluation protocol.
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - The robot and its tasks:
      - The authors' robot: robot.md
      - Tasks: tasks.md
      - Energy metrics: energy.md
  - Controllers:
      - Controllers and the evaluation protocol: controllers.md
      - PPO: ppo.md
  - Results:
      - The reproduced comparison: comparison.md
      - How little power a slither takes: frontier.md
      - Validation against the authors' logs: validation.md
      - The evaluation protocol: protocol.md
      - Reproduction: reproduction.md
      - MuJoCo releases: versions.md
      - Benchmarks: benchmarks.md
  - Engineering:
      - Architecture: architecture.md
      - Reliability: reliability.md
      - Integrations: integrations.md
  - API reference: api.md
# Every page must be in the nav, and every link and anchor must resolve:
# under --strict each of these warnings fails the build.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  # docs/index.md includes the README's quick start, task table and
  # results from their marked sections, so they are written once.
  - pymdownx.snippets:
      base_path: ['.']
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ['.']
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ['!^_']
            heading_level: 2
            # The API page renders what the docstrings say; their style is
            # not what this build checks (tests/docs_test.py checks links).
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
