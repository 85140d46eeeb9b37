"""The tasks' parameters: one frozen config per task family, checked once.

A task takes its family's config (`VelocityConfig`, `TrackingConfig`,
`WheellessConfig`) or the keyword arguments that build it: the config's
fields *are* the task's kwargs, so a name is known or unknown in one place,
and `task.config` reads back every resolved value. `__post_init__` checks
and normalises each value, naming the field at fault. Three checks need the
robot (a damaged joint's index, the initial noise within the joint range,
`control_timestep` against the physics timestep): they run when the config
is built with `snake_config`, as the task builds it, which also fills in
the fields that default to the snake's own values.

Besides these fields, `suite.load` takes the snake constants
(`SNAKE_KWARGS`: a `preset` and the fields of `robot.SnakeConfig`) and the
`snake` and `arena` entities (`ENTITY_KWARGS`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence, Union

import numpy as np

from snake_suite.models import robot

__all__ = ['CONTROL_TIMESTEP', 'EPISODE_STEPS', 'TRAINING_SCHEDULE',
    'VELOCITY_READINGS', 'DEFAULT_READING', 'check_reading', 'Variation',
    'ROBUSTNESS_OPTIONS', 'DAMAGE_MODES', 'JointDamage',
    'parse_damaged_joints', 'TRACKS', 'SET_DISTANCE', 'MIN_DISTANCE',
    'MAX_DISTANCE', 'TARGET_SPEED', 'REWARD_MODES', 'AXIAL_FRICTION',
    'LATERAL_FRICTION', 'SNAKE_KWARGS', 'ENTITY_KWARGS', 'VelocityConfig',
    'TrackingConfig', 'WheellessConfig']

# --- The velocity task's defaults (the paper's) ----------------------------
CONTROL_TIMESTEP = 0.05  # s, the paper's 50 ms per step.
EPISODE_STEPS = 1000  # control steps per episode.
TRAINING_SCHEDULE = (0.05, 0.10, 0.15, 0.20, 0.25)  # m/s, per episode.
# The velocity readings of a step (`snake_suite.tasks.snake`'s docstring),
# in report order.
VELOCITY_READINGS = ('com_progress', 'head_progress', 'authors')
DEFAULT_READING = 'com_progress'
# The task options that make a robustness variant (docs/tasks.md, "Robustness
# variants"); every task built on TrackVelocity takes them.
ROBUSTNESS_OPTIONS = ('floor_friction', 'mass_scale', 'wheel_hinge_damping',
                      'damaged_joints', 'initial_joint_noise',
                      'initial_heading')
DAMAGE_MODES = ('locked', 'weak')
_DAMAGE_FIELDS = ('joint', 'mode', 'fraction', 'from_step')
# A fixed value for every episode, or a (min, max) range drawn uniformly at
# each episode start.
Variation = Union[float, tuple[float, float]]

# --- The tracking tasks' defaults: the authors' track generator ("TG") and
# tracking environments ("ENV"), `snake_suite.tasks.tracking`'s docstring.
TRACKS = ('line', 'wave', 'zigzag', 'circle', 'random')
SET_DISTANCE = 4.0  # m: ENV `target_distance` ("final"), also TG's default.
MIN_DISTANCE = 2.0  # m: TG `target_dist_min`; a closer target jumps ahead.
MAX_DISTANCE = 6.0  # m: TG `target_dist_max`; a farther target waits.
TARGET_SPEED = 0.3  # m/s: TG `target_v`, the target's speed along the track.
REWARD_MODES = ('distance', 'authors')

# --- The wheel-less task's defaults: the friction Hu et al. (PNAS 2009)
# measured for milk snakes on cloth, forward mu_f 0.11 and transverse mu_t
# 0.20 (mu_t / mu_f 1.8). The authors' servos (3.5 N m) bend the 27 kg
# snake against it; at mu_t = 0.5 most gaits tried here stall.
AXIAL_FRICTION = 0.11
LATERAL_FRICTION = 0.20

# The kwargs of every task besides its config's fields: the snake constants
# (with a preset) that build its robot, and the entities themselves.
SNAKE_KWARGS = frozenset(robot.SnakeConfig.field_names()) | {'preset'}
ENTITY_KWARGS = frozenset({'snake', 'arena'})


def check_reading(name: str, what: str = 'reward_velocity') -> str:
  """`name` if it is a velocity reading, else ValueError naming them."""
  if not isinstance(name, str) or name not in VELOCITY_READINGS:
    raise ValueError(f'{what} must be one of {list(VELOCITY_READINGS)}, got '
                     f'{name!r}.')
  return name


@dataclasses.dataclass(frozen=True)
class JointDamage:
  """One failed joint, from a control step on.

  'locked': a seized joint. At the start of step `from_step` its range
  becomes [q, q], q its angle then, so MuJoCo's joint-limit constraint
  holds it there (as soft as the joint's own limit: under the reference
  gait it strays by about 0.02 rad), and its actuator's force range
  becomes [0, 0], so the dead servo neither pushes against the lock nor
  counts power. A stiff servo would instead be unstable with the Euler
  integrator at 12.5 ms, and an equality constraint would have to be added
  to the model, changing every task's numbers.
  'weak': its actuator's force range becomes `fraction` times the nominal
  one (0 leaves a limp joint); the joint keeps its range.

  Attributes:
    joint: 1..n_joints, head joint 1 (the model's joint_<i>, the tables'
      power_j<i>_w; observation index joint - 1).
    mode: 'locked' or 'weak'.
    fraction: For 'weak', the share of the force limit left, in [0, 1];
      None for 'locked'.
    from_step: The control step from which the damage holds (0: the whole
      episode). It lasts to the episode's end; a later entry for the same
      joint replaces it from its own step.
  """

  joint: int
  mode: str
  fraction: float | None = None
  from_step: int = 0


def parse_damaged_joints(value, n_joints: int | None, episode_steps: int
                         ) -> tuple[JointDamage, ...]:
  """Checks a `damaged_joints` argument; returns it as `JointDamage`s.

  Args:
    value: A sequence of `JointDamage` or of dicts with its fields (see
      `VelocityConfig.damaged_joints`); None or empty for none.
    n_joints: Joints of the snake; None (not known yet) checks only that a
      joint is an integer >= 1.
    episode_steps: Control steps per episode; from_step must be below.

  Raises:
    ValueError: Naming damaged_joints[i] and the field at fault.
  """
  if value is None:
    return ()
  if isinstance(value, (Mapping, JointDamage, str)) or not isinstance(
      value, Sequence):
    raise ValueError(f'damaged_joints must be a sequence of dicts or '
                     f'JointDamage, got {value!r}.')
  parsed = []
  for k, entry in enumerate(value):
    where = f'damaged_joints[{k}]'
    if isinstance(entry, JointDamage):
      entry = dataclasses.asdict(entry)
    if not isinstance(entry, Mapping):
      raise ValueError(f'{where} must be a dict with keys '
                       f'{list(_DAMAGE_FIELDS)}, got {entry!r}.')
    unknown = set(entry) - set(_DAMAGE_FIELDS)
    if unknown:
      raise ValueError(f'{where} has unknown keys {sorted(unknown)}; valid: '
                       f'{list(_DAMAGE_FIELDS)}.')
    joint = entry.get('joint')
    if not _is_integer(joint) or not 1 <= joint <= (n_joints or joint):
      raise ValueError(f"{where}: joint must be an integer in "
                       f"1..{n_joints or 'n_joints'} (head joint 1), got "
                       f"{joint!r}.")
    mode = entry.get('mode')
    if mode not in DAMAGE_MODES:
      raise ValueError(f'{where}: mode must be one of {list(DAMAGE_MODES)}, '
                       f'got {mode!r}.')
    fraction = entry.get('fraction')
    if mode == 'weak':
      if not _is_real(fraction) or not 0 <= fraction <= 1:
        raise ValueError(f'{where}: fraction must be a number in [0, 1] for '
                         f"mode 'weak', got {fraction!r}.")
      fraction = float(fraction)
    elif fraction is not None:
      raise ValueError(f"{where}: fraction is for mode 'weak', not "
                       f'{mode!r}; got {fraction!r}.')
    from_step = entry.get('from_step', 0)
    if not _is_integer(from_step) or not 0 <= from_step < episode_steps:
      raise ValueError(f'{where}: from_step must be an integer in [0, '
                       f'{episode_steps}) (episode_steps), got '
                       f'{from_step!r}.')
    parsed.append(JointDamage(int(joint), mode, fraction, int(from_step)))
  seen = set()
  for k, damage in enumerate(parsed):
    key = (damage.joint, damage.from_step)
    if key in seen:
      raise ValueError(f'damaged_joints[{k}]: joint {damage.joint} already '
                       f'has damage from step {damage.from_step}.')
    seen.add(key)
  return tuple(parsed)


def _is_integer(value) -> bool:
  return isinstance(value, (int, np.integer)) and not isinstance(
      value, (bool, np.bool_))


def _is_real(value) -> bool:
  """A finite real number (bool excluded)."""
  return (isinstance(value, (int, float, np.integer, np.floating))
          and not isinstance(value, (bool, np.bool_))
          and bool(np.isfinite(value)))


def _check_speed(name: str, value) -> None:
  if not isinstance(value, (int, float, np.floating, np.integer)) or not (
      np.isfinite(value)) or value < 0:
    raise ValueError(f'{name} must be a finite speed >= 0 m/s, got {value!r}.')


def _check_positive(name: str, value, what: str = 'a finite number',
                    unit: str = '') -> float:
  """`value` as a float if it is a finite number > 0 (bool excluded)."""
  if not _is_real(value) or value <= 0:
    raise ValueError(f'{name} must be {what} > 0{unit}, got {value!r}.')
  return float(value)


def _check_variation(name: str, value, *, positive: bool = False,
                     signed: bool = False, bound: float | None = None
                     ) -> float | tuple[float, float] | None:
  """Checks a `Variation` option: None, a number or a (min, max) pair.

  Args:
    name: The argument, for the messages.
    value: What was passed.
    positive: Values must be > 0 (else >= 0).
    signed: Values may be negative (angles).
    bound: A pair's values must lie in [-bound, bound] (the joint range).

  Returns:
    None, a float, or a (min, max) tuple of floats.

  Raises:
    ValueError: Naming `name`: not a number or pair, NaN or infinite,
      negative, min > max, or outside the bound.
  """
  if value is None:
    return None
  pair = isinstance(value, (tuple, list, np.ndarray))
  values = tuple(value) if pair else (value,)
  if pair and len(values) != 2:
    raise ValueError(f'{name} must be a number or a (min, max) pair, got '
                     f'{value!r}.')
  for v in values:
    if not _is_real(v):
      raise ValueError(f'{name} must hold finite numbers, got {value!r}.')
    if not signed and (v < 0 or (positive and v == 0)):
      bound_text = '> 0' if positive else '>= 0'
      raise ValueError(f'{name} must be {bound_text}, got {value!r}.')
  values = tuple(float(v) for v in values)
  if not pair:
    return values[0]
  if values[0] > values[1]:
    raise ValueError(f'{name} must be (min, max) with min <= max, got '
                     f'{value!r}.')
  if bound is not None and max(abs(v) for v in values) > bound:
    raise ValueError(f'{name} must lie within the joint range +-{bound:.4f} '
                     f'rad, got {value!r}.')
  return values


def _set(config, **values) -> None:
  """Writes normalised values into a frozen config (from __post_init__)."""
  for name, value in values.items():
    object.__setattr__(config, name, value)


@dataclasses.dataclass(frozen=True, kw_only=True)
class VelocityConfig:
  """The velocity task's parameters (`TrackVelocity`), robustness included.

  The robustness options (docs/tasks.md, "Robustness variants") are all off
  by default, when the task's numbers are exactly those without them. A
  `Variation` is a number (a fixed value for every episode) or a (min, max)
  pair drawn uniformly at each episode start with the environment's random
  state, so a seed repeats its draws. The draws come after the schedule's,
  in the order floor_friction, mass_scale, wheel_hinge_damping,
  initial_joint_noise, initial_heading; each episode sets its values from
  the model's nominal ones, so draws never compound.

  Raises:
    ValueError: An invalid value, naming its field.
  """

  target_velocity: float | None = None
  """Fixed target speed v_t, m/s; None takes it from `schedule` each
  episode."""
  schedule: tuple[float, ...] = TRAINING_SCHEDULE
  """Target speeds, m/s, an episode draws from when `target_velocity` is
  None (the paper's training schedule)."""
  schedule_mode: str = 'cycle'
  """'cycle' (the paper: the schedule in order, one value per episode) or
  'random' (a uniform draw with the environment's random state)."""
  episode_steps: int = EPISODE_STEPS
  """Control steps per episode (fixed length, no early end)."""
  physics_timestep: float | None = None
  """MuJoCo timestep, s, dividing control_timestep; None takes the snake's
  (12.5 ms for the authors' robot). In `suite.load`'s task_kwargs the name
  is the snake constant, which builds the robot with it."""
  control_timestep: float = CONTROL_TIMESTEP
  """Duration of one agent step, s."""
  phi_dot_max: float | None = None
  """Joint speed normalising P_hat, rad/s; None takes the snake's (25
  rad/s, the authors' normaliser). In task_kwargs, the snake constant."""
  power_scale_w: float | None = None
  """A training option, not the paper's reward, W: the reward's power term
  uses P / power_scale_w (capped at 1) instead of P_hat. On the authors'
  robot P_hat = P / 4000 W, so r_P moves by under 1 % over the gaits'
  5-100 W and barely shapes a policy; a scale near the gaits' power makes
  it act. None: the paper's reward. Reported P_hat and every metric are
  unchanged."""
  warmup_episodes: int = 0
  """The task's first this many episodes (counted from its construction)
  use `warmup_velocity`; the later ones take `target_velocity`, or the
  schedule from its first value (in 'cycle' mode). The paper's PPO
  protocol: 100 episodes at 0.10 m/s. 0: no warm-up."""
  warmup_velocity: float = 0.1
  """Target speed of the warm-up episodes, m/s."""
  floor_friction: Variation | None = None
  """Sliding friction coefficient of the wheel-floor contacts (no unit), in
  place of the wheels' nominal one (1.25 on the authors' robot), >= 0. It
  is written into the wheel geoms, whose priority 1 makes a contact take
  the wheel's friction whatever the floor's (else MuJoCo takes the larger,
  and a floor below 1.25 would change nothing); chassis-floor contacts,
  only if the snake tips over, keep theirs."""
  mass_scale: Variation | None = None
  """Factor (no unit, > 0) on the mass and inertia of every body of the
  snake, modules and wheels: the robot built with `density` times it. The
  model's derived constants follow (`mj_setConst`)."""
  wheel_hinge_damping: Variation | None = None
  """Damping of the passive wheel hinges, N m s/rad, >= 0, in place of the
  snake constant `wheel_damping` (0.2 on the authors' robot), which builds
  the model."""
  damaged_joints: tuple[JointDamage, ...] = ()
  """Joints that fail: `JointDamage`s, or dicts of its fields {'joint':
  1..n_joints (head joint 1), 'mode': 'locked' or 'weak', 'fraction': for
  'weak', the share of the force limit left, in [0, 1], 'from_step': the
  control step from which it holds, default 0}. See `JointDamage`."""
  initial_joint_noise: Variation | None = None
  """Perturbs the initial joint angles, rad: a number is the standard
  deviation of a normal draw per joint, clipped to the joint range; a
  (min, max) pair a uniform draw per joint within the joint range. None: a
  straight snake."""
  initial_heading: Variation | None = None
  """Initial yaw of the snake about its head tip, rad: a number (fixed) or
  a (min, max) pair (uniform). None: heading +x."""
  reward_velocity: str = DEFAULT_READING
  """The velocity reading the reward compares with v_t
  (`VELOCITY_READINGS`): 'com_progress' (the suite's task), or 'authors' to
  train on the paper's scale, as the authors did. Reported figures are
  unchanged."""
  snake_config: dataclasses.InitVar[robot.SnakeConfig | None] = None
  """The robot the task runs (not a field): fills in physics_timestep and
  phi_dot_max, and bounds damaged_joints, initial_joint_noise and
  control_timestep. The task passes its snake's."""

  @classmethod
  def names(cls) -> frozenset[str]:
    """The fields: the kwargs a task of this config takes for it."""
    return frozenset(f.name for f in dataclasses.fields(cls))

  def __post_init__(self, snake_config: robot.SnakeConfig | None):
    if self.target_velocity is not None:
      _check_speed('target_velocity', self.target_velocity)
      _set(self, target_velocity=float(self.target_velocity))
    schedule = tuple(float(v) for v in self.schedule)
    if not schedule:
      raise ValueError('schedule must hold at least one target velocity.')
    for v in schedule:
      _check_speed('schedule entry', v)
    if self.schedule_mode not in ('cycle', 'random'):
      raise ValueError(f"schedule_mode must be 'cycle' or 'random', got "
                       f'{self.schedule_mode!r}.')
    steps = self.episode_steps
    if not isinstance(steps, (int, np.integer)) or steps < 1:
      raise ValueError(f'episode_steps must be an integer >= 1, got '
                       f'{steps!r}.')
    warmup = self.warmup_episodes
    if not _is_integer(warmup) or warmup < 0:
      raise ValueError(f'warmup_episodes must be an integer >= 0, got '
                       f'{warmup!r}.')
    _check_speed('warmup_velocity', self.warmup_velocity)
    physics, phi_dot_max = self.physics_timestep, self.phi_dot_max
    if physics is not None:
      physics = _check_positive('physics_timestep', physics, unit=' s')
    if snake_config is not None:
      physics = physics if physics is not None else (
          snake_config.physics_timestep)
      phi_dot_max = phi_dot_max if phi_dot_max is not None else (
          snake_config.phi_dot_max)
    control = self.control_timestep
    if (isinstance(control, (bool, np.bool_))
        or not isinstance(control, (int, float, np.number))
        or not math.isfinite(control) or control <= 0
        or (physics is not None and control < physics)):
      # composer would accept it and the first step fail with an unrelated
      # "min() arg is an empty sequence".
      at = f' ({physics} s)' if physics is not None else ' (> 0)'
      raise ValueError(f'control_timestep must be a finite number >= '
                       f'physics_timestep{at}, got {control!r}.')
    n_joints = joint_range = None
    if snake_config is not None:
      n_joints, joint_range = snake_config.n_joints, snake_config.joint_range
    _set(self, schedule=schedule, episode_steps=int(steps),
         control_timestep=float(control),
         warmup_episodes=int(warmup),
         warmup_velocity=float(self.warmup_velocity),
         physics_timestep=physics,
         phi_dot_max=(None if phi_dot_max is None else _check_positive(
             'phi_dot_max', phi_dot_max, 'a finite speed', ' rad/s')),
         power_scale_w=(None if self.power_scale_w is None else
                        _check_positive('power_scale_w', self.power_scale_w,
                                        'None or a finite power', ' W')),
         floor_friction=_check_variation('floor_friction',
                                         self.floor_friction),
         mass_scale=_check_variation('mass_scale', self.mass_scale,
                                     positive=True),
         wheel_hinge_damping=_check_variation('wheel_hinge_damping',
                                              self.wheel_hinge_damping),
         damaged_joints=parse_damaged_joints(
             self.damaged_joints, n_joints, int(steps)),
         initial_joint_noise=_check_variation(
             'initial_joint_noise', self.initial_joint_noise, signed=True,
             bound=joint_range),
         initial_heading=_check_variation('initial_heading',
                                          self.initial_heading, signed=True),
         reward_velocity=check_reading(self.reward_velocity))

  @property
  def robustness_options(self) -> dict[str, object]:
    """The robustness options given (not None or empty), in their order."""
    options = {name: getattr(self, name) for name in ROBUSTNESS_OPTIONS}
    return {k: v for k, v in options.items() if v is not None and v != ()}


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrackingConfig(VelocityConfig):
  """The tracking tasks' parameters (`TrackTarget`): the velocity task's,
  whose `target_velocity` is now the target's speed along the track.

  Raises:
    ValueError: An unknown track or reward mode, distances that are not
      0 < min_distance <= set_distance <= max_distance with min_distance <
      max_distance, or an invalid velocity-task value, named.
  """

  track: str = 'line'
  """One of `TRACKS`. 'random' draws a new track every episode with the
  environment's random state."""
  set_distance: float = SET_DISTANCE
  """d*, the head-to-target distance the reward asks for, m."""
  min_distance: float = MIN_DISTANCE
  """A target closer than this to the head jumps ahead to it, m."""
  max_distance: float = MAX_DISTANCE
  """A target farther than this from the head waits, m."""
  target_velocity: float | None = TARGET_SPEED
  """The target's speed along the track, m/s (0.3, the authors'); None
  takes it from `schedule` per episode, as the velocity task does."""
  reward_mode: str = 'distance'
  """'distance' (the closeness after the step, in [0, 1]) or 'authors'
  (its change over the step)."""
  head_camera: bool = False
  """Add the `head_camera` observation (renders offscreen)."""

  def __post_init__(self, snake_config: robot.SnakeConfig | None):
    if self.track not in TRACKS:
      raise ValueError(f'Unknown track {self.track!r}; valid tracks: '
                       f'{list(TRACKS)}.')
    distances = {}
    for name in ('set_distance', 'min_distance', 'max_distance'):
      distances[name] = _check_positive(name, getattr(self, name),
                                        'a finite distance', ' m')
    low, mid, high = (distances[k] for k in (
        'min_distance', 'set_distance', 'max_distance'))
    if not low <= mid <= high or low == high:
      raise ValueError(
          f'need min_distance <= set_distance <= max_distance and '
          f'min_distance < max_distance, got '
          f'min_distance={self.min_distance!r}, '
          f'set_distance={self.set_distance!r}, '
          f'max_distance={self.max_distance!r}.')
    if self.reward_mode not in REWARD_MODES:
      raise ValueError(f'reward_mode must be one of {list(REWARD_MODES)}, '
                       f'got {self.reward_mode!r}.')
    if not isinstance(self.head_camera, (bool, np.bool_)):
      raise ValueError(f'head_camera must be True or False, got '
                       f'{self.head_camera!r}.')
    _set(self, head_camera=bool(self.head_camera), **distances)
    super().__post_init__(snake_config)


@dataclasses.dataclass(frozen=True, kw_only=True)
class WheellessConfig(VelocityConfig):
  """The wheel-less task's parameters (`TrackVelocityWheelless`): the
  velocity task's and the floor's anisotropic friction.

  Raises:
    ValueError: A friction coefficient that is not a finite number > 0,
      lateral_friction < axial_friction, or an invalid velocity-task value,
      named.
  """

  axial_friction: float = AXIAL_FRICTION
  """mu_f, Coulomb friction (no unit) along each module's axis."""
  lateral_friction: float = LATERAL_FRICTION
  """mu_t, Coulomb friction across each module's axis; at least
  `axial_friction`."""

  def __post_init__(self, snake_config: robot.SnakeConfig | None):
    axial = _check_positive('axial_friction', self.axial_friction)
    lateral = _check_positive('lateral_friction', self.lateral_friction)
    if lateral < axial:
      raise ValueError(
          f'lateral_friction must be >= axial_friction (friction is lower '
          f'along the modules than across them), got '
          f'{self.lateral_friction!r} < {self.axial_friction!r}.')
    _set(self, axial_friction=axial, lateral_friction=lateral)
    super().__post_init__(snake_config)

