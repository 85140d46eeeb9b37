"""The wheeled snake of Bing et al. (IJCAI 2019), built procedurally.

The robot is a chain of identical modules joined by yaw hinges. Every module
rides on two passive, damped wheels, so that it rolls easily along its own
axis and resists being pushed sideways: the anisotropic friction a real
snake gets from its scales.

With ``wheels=False`` the same modules have no wheels: each slides on a
belly of two massless runners, thin capsules along the module's lower
edges, whose floor contacts MuJoCo orients along the module axis, so that a
task can give them a lower friction along the axis than across it
(`snake_suite.tasks.wheelless`, the paper's stated future work). Two
runners, not the module's own capsule: a single capsule under the axis
lets the whole snake roll sideways like a log (measured: pushed sideways
with 0.3 of its weight against friction 0.5, it rolled 0.94 m in 1 s).
The box and capsule then never touch the floor (MuJoCo orients a box's
contact frame by the world axes, not the box's).

Every constant is a field of `SnakeConfig`; the named presets of
`snake_suite.models.presets` fill them in. The default, ``'bing2019'``, is
the authors' published model (commit e413ec3 of their repository): box plus
capsule modules, cylinder wheels, MuJoCo position actuators with gear 0.175.

Frames: a module's body frame sits at its front end, on the module axis, where
the joint to the module ahead is; the module extends backwards (-x). Joint
numbering: joint 1 sits between the head (module 0) and module 1, joint
``n_modules - 1`` in front of the tail module. Observations and actions use
this order, head first.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from dm_control import composer, mjcf
from dm_control.composer.observation import observable

from snake_suite.models import presets

__all__ = ['ACTION_LIMIT', 'CAMERA_HEIGHT', 'MAX_MODULES',
    'RUNNER_RADIUS_FRACTION', 'SnakeConfig', 'Snake', 'SnakeObservables']

ACTION_LIMIT = 1.5  # the paper's action range is [-1.5, 1.5].
CAMERA_HEIGHT = 0.025  # m above the head's front end: the authors' camera.

ActuatorType = Literal['servo', 'torque']
# The wheel-less belly: runner radius as a fraction of the capsule's, and
# its inset from the box's side (so the runners stay inside the module).
RUNNER_RADIUS_FRACTION = 0.2
_DEFAULTS = presets.values(presets.DEFAULT)


def _field(name: str):
  value = _DEFAULTS[name]
  return dataclasses.field(default=value)


# The longest snake a config accepts. Module i is a child body of module
# i - 1, so dm_control's MJCF writer recurses once per module: 1000 modules
# exceed Python's recursion limit, and the build time grows quadratically
# (0.9 s at 100 modules, 2.7 s at 200, 6 s at 300 on the reference machine;
# 10**6 modules took 12 GB and never finished). 200 is 22 times the paper's
# nine, and the limit is checked before anything is built.
MAX_MODULES = 200


@dataclasses.dataclass(frozen=True)
class SnakeConfig:
  """Every physical constant of the snake, in one place.

  The defaults are the ``'bing2019'`` preset; `SnakeConfig.from_preset`
  builds any preset with overrides. `models/presets.py` gives the source of
  every value. The task, the batched engine and the benchmarks build from the
  same config, so they simulate the same robot.
  """

  n_modules: int = _field('n_modules')
  module_length: float = _field('module_length')
  body_half_size: tuple[float, float, float] = _field('body_half_size')
  body_offset: float = _field('body_offset')
  capsule_radius: float = _field('capsule_radius')
  capsule_span: tuple[float, float] = _field('capsule_span')
  density: float = _field('density')
  wheels: bool = _field('wheels')
  wheel_shape: str = _field('wheel_shape')
  wheel_radius: float = _field('wheel_radius')
  wheel_width: float = _field('wheel_width')
  wheel_lateral: float = _field('wheel_lateral')
  wheel_drop: float = _field('wheel_drop')
  wheel_damping: float = _field('wheel_damping')
  wheel_friction: tuple[float, float, float] = _field('wheel_friction')
  body_friction: tuple[float, float, float] = _field('body_friction')
  condim: int = _field('condim')
  margin: float = _field('margin')
  wheel_solimp: tuple[float, float, float] | None = _field('wheel_solimp')
  joint_armature: float = _field('joint_armature')
  joint_frictionloss: float = _field('joint_frictionloss')
  joint_range_deg: float = _field('joint_range_deg')
  actuator: ActuatorType = _field('actuator')
  servo_kp: float = _field('servo_kp')
  servo_kv: float = _field('servo_kv')
  servo_target: str = _field('servo_target')
  ctrl_limit: float = _field('ctrl_limit')
  force_limit: float = _field('force_limit')
  gear: float = _field('gear')
  phi_dot_max: float = _field('phi_dot_max')
  physics_timestep: float = _field('physics_timestep')

  @classmethod
  def from_preset(cls, preset: str = presets.DEFAULT,
                  **overrides) -> 'SnakeConfig':
    """A preset's values with `overrides` on top.

    Raises:
      ValueError: Unknown preset or field, or an out-of-range value.
    """
    unknown = set(overrides) - set(cls.field_names())
    if unknown:
      raise ValueError(f'Unknown snake parameters {sorted(unknown)}; valid: '
                       f'{sorted(cls.field_names())}.')
    return cls(**{**presets.values(preset), **overrides})

  @classmethod
  def field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))

  def __post_init__(self):
    if (not isinstance(self.n_modules, (int, np.integer))
        or isinstance(self.n_modules, bool) or not
        2 <= self.n_modules <= MAX_MODULES):
      raise ValueError(
          f'n_modules must be an integer in [2, {MAX_MODULES}] (MAX_MODULES: '
          'each module nests in the previous one, so building grows '
          'quadratically and deeper models exhaust Python\'s recursion '
          f'limit), got {self.n_modules!r}.')
    if not isinstance(self.wheels, (bool, np.bool_)):
      raise ValueError(f'wheels must be True or False, got {self.wheels!r}.')
    choices = {'actuator': ('servo', 'torque'),
               'wheel_shape': ('cylinder', 'sphere'),
               'servo_target': ('length', 'angle'), 'condim': (1, 3, 4, 6)}
    for name, valid in choices.items():
      if getattr(self, name) not in valid:
        raise ValueError(f'{name} must be one of {list(valid)}, got '
                         f'{getattr(self, name)!r}.')
    positive = ('module_length', 'density', 'wheel_radius', 'wheel_width',
                'force_limit', 'gear', 'ctrl_limit', 'phi_dot_max',
                'physics_timestep', 'joint_range_deg')
    non_negative = ('body_offset', 'capsule_radius', 'wheel_lateral',
                    'wheel_drop', 'wheel_damping', 'margin', 'joint_armature',
                    'joint_frictionloss', 'servo_kp', 'servo_kv')
    for name in positive + non_negative:
      value = getattr(self, name)
      if not isinstance(value, (int, float, np.number)) or not (
          np.isfinite(value)) or value < 0 or (name in positive and
                                               value == 0):
        bound = '> 0' if name in positive else '>= 0'
        raise ValueError(f'{name} must be a finite number {bound}, got '
                         f'{value!r}.')
    for name, size in (('body_half_size', 3), ('capsule_span', 2),
                       ('wheel_friction', 3), ('body_friction', 3)):
      value = np.asarray(getattr(self, name), dtype=float)
      if value.shape != (size,) or not np.isfinite(value).all() or (
          value < 0).any():
        raise ValueError(f'{name} must be {size} finite numbers >= 0, got '
                         f'{getattr(self, name)!r}.')
    if min(self.body_half_size) <= 0:
      raise ValueError(f'body_half_size must be > 0, got '
                       f'{self.body_half_size!r}.')
    if not self.wheels:
      # Without wheels the runners carry the snake at the capsule's lowest
      # line: the box must not reach below it (it has no floor contact).
      if self.capsule_radius <= 0:
        raise ValueError('wheels=False needs capsule_radius > 0: the '
                         'runners rest at the capsule\'s lowest line; got '
                         f'{self.capsule_radius!r}.')
      if self.body_half_size[2] > self.capsule_radius:
        raise ValueError(
            'wheels=False needs body_half_size[2] <= capsule_radius (the '
            'box must not reach below the capsule); got '
            f'{self.body_half_size[2]!r} > {self.capsule_radius!r}.')
    if self.joint_range_deg > 180:
      raise ValueError(f'joint_range_deg must be <= 180, got '
                       f'{self.joint_range_deg!r}.')
    if self.wheel_solimp is not None:
      solimp = np.asarray(self.wheel_solimp, dtype=float)
      if solimp.shape != (3,) or not ((solimp[:2] > 0) & (solimp[:2] < 1)
                                      ).all() or solimp[2] <= 0:
        raise ValueError('wheel_solimp must be None or (dmin, dmax, width) '
                         f'with 0 < dmin, dmax < 1, width > 0; got '
                         f'{self.wheel_solimp!r}.')

  @property
  def n_joints(self) -> int:
    return self.n_modules - 1

  @property
  def n_wheels(self) -> int:
    """Two per module, none with ``wheels=False``."""
    return 2 * self.n_modules if self.wheels else 0

  @property
  def joint_range(self) -> float:
    """Yaw joint limit in rad (symmetric)."""
    return math.radians(self.joint_range_deg)

  @property
  def torque_limit(self) -> float:
    """Largest joint torque in N m: force limit times gear."""
    return self.force_limit * self.gear

  @property
  def axle_height(self) -> float:
    """Height of the module axis above the floor, the snake at rest.

    On the wheels, or without them on the runners, whose lowest line is
    the capsule's (so the capsule radius).
    """
    if not self.wheels:
      return self.capsule_radius
    return self.wheel_drop + self.wheel_radius

  @property
  def ctrl_range(self) -> float:
    """Symmetric ctrl limit: the servo's ctrl range, or the motor's force."""
    return self.ctrl_limit if self.actuator == 'servo' else self.force_limit

  def action_to_ctrl(self, action: np.ndarray) -> np.ndarray:
    """The one action -> ctrl map: clip to +-1.5, scale to the ctrl range.

    For the authors' servo the scale is 1 (the action is the ctrl); for the
    `light` servo an action of 1.5 is a 90 deg target; for torque motors it
    is the full force.
    """
    scale = self.ctrl_range / ACTION_LIMIT
    return np.clip(action, -ACTION_LIMIT, ACTION_LIMIT) * scale

  def ctrl_to_action(self, ctrl: np.ndarray) -> np.ndarray:
    """The inverse of `action_to_ctrl` within the ranges."""
    return np.asarray(ctrl) * (ACTION_LIMIT / self.ctrl_range)


class Snake(composer.Robot):
  """A snake: ``n_modules`` modules, yaw hinges, two wheels each (or none)."""

  def _build(self, config: SnakeConfig | None = None, name: str = 'snake',
             preset: str | None = None, **overrides):
    """Builds the MJCF model.

    Args:
      config: The physical constants; None builds `preset`.
      name: Model name, the namespace of every element.
      preset: A preset of `snake_suite.models.presets` (default 'bing2019');
        only without `config`.
      **overrides: Fields of `SnakeConfig` to change, e.g. `n_modules=5`.

    Raises:
      ValueError: A constant is out of range, or a preset or field unknown.
    """
    if config is not None and preset is not None:
      raise ValueError('Pass a config or a preset, not both.')
    if config is None:
      config = SnakeConfig.from_preset(preset or presets.DEFAULT, **overrides)
    elif overrides:
      config = SnakeConfig.from_preset(presets.DEFAULT, **{
          **dataclasses.asdict(config), **overrides})
    self._config = c = config
    self._mjcf_root = mjcf.RootElement(model=name)
    self._make_defaults()

    parent = self._mjcf_root.worldbody
    self._modules, self._joints = [], []
    self._wheels, self._wheel_joints, self._wheel_geoms = [], [], []
    self._belly_geoms = []
    for i in range(c.n_modules):
      pos = (0.0, 0.0, c.axle_height) if i == 0 else (-c.module_length, 0, 0)
      body = parent.add('body', name=f'module_{i}', pos=pos)
      if i > 0:
        self._joints.append(body.add('joint', name=f'joint_{i}',
                                     dclass='yaw'))
      body.add('geom', name=f'chassis_{i}', dclass='chassis',
               pos=(-c.body_offset, 0, 0))
      if c.capsule_radius > 0:
        start, end = c.capsule_span
        body.add('geom', name=f'capsule_{i}', dclass='chassis',
                 type='capsule', size=(c.capsule_radius,),
                 fromto=(-start, 0, 0, -end, 0, 0))
        if not c.wheels:
          self._add_runners(body, i)
      for side, sign in ((('left', 1.0), ('right', -1.0)) if c.wheels
                         else ()):
        wheel = body.add('body', name=f'wheel_{side}_{i}', pos=(
            -c.body_offset, sign * c.wheel_lateral, -c.wheel_drop))
        self._wheels.append(wheel)
        self._wheel_joints.append(wheel.add(
            'joint', name=f'wheel_{side}_{i}', dclass='wheel'))
        self._wheel_geoms.append(wheel.add(
            'geom', name=f'wheel_{side}_{i}', dclass='wheel'))
      parent = body
      self._modules.append(body)

    head, tail = self._modules[0], self._modules[-1]
    self._head_site = head.add('site', name='head', pos=(0, 0, 0),
                               size=(0.01,), rgba=(1, 0.2, 0.2, 1))
    self._head_centre_site = head.add('site', name='head_centre',
                                      pos=(-c.body_offset, 0, 0),
                                      size=(0.01,), rgba=(1, 0.5, 0.2, 1))
    self._camera_site = head.add('site', name='head_camera',
                                 pos=(0, 0, CAMERA_HEIGHT), size=(0.005,))
    self._tail_site = tail.add('site', name='tail',
                               pos=(-c.module_length, 0, 0), size=(0.01,),
                               rgba=(0.2, 0.2, 1, 1))
    head.add('camera', name='egocentric', pos=(0, 0, CAMERA_HEIGHT),
             xyaxes=(0, -1, 0, 0, 0, 1), fovy=90)

    self._actuators = []
    for i, joint in enumerate(self._joints, start=1):
      kind = 'servo' if c.actuator == 'servo' else 'motor'
      self._actuators.append(self._add_actuator(f'{kind}_{i}', joint))

    sensor = self._mjcf_root.sensor
    sensor.add('subtreecom', name='com', body=head)
    sensor.add('framepos', name='head_pos', objtype='site',
               objname=self._head_site)
    sensor.add('framepos', name='tail_pos', objtype='site',
               objname=self._tail_site)
    sensor.add('velocimeter', name='head_vel', site=self._head_centre_site)
    for i, joint in enumerate(self._joints, start=1):
      sensor.add('jointactuatorfrc', name=f'torque_{i}', joint=joint)

  def _make_defaults(self) -> None:
    c = self._config
    default = self._mjcf_root.default
    default.geom.set_attributes(density=c.density, margin=c.margin,
                                condim=c.condim)
    default.joint.set_attributes(armature=c.joint_armature,
                                 frictionloss=c.joint_frictionloss, damping=0)
    yaw = default.add('default', dclass='yaw')
    yaw.joint.set_attributes(type='hinge', axis=(0, 0, 1), limited=True,
                             range=(-c.joint_range, c.joint_range))
    # Self-collisions are off (contype 0): only floor contacts are computed.
    chassis = default.add('default', dclass='chassis')
    # Without wheels only the runners touch the floor: a box's contact
    # frame follows the world axes, so its friction could not be anisotropic.
    chassis.geom.set_attributes(
        type='box', size=c.body_half_size, contype=0,
        conaffinity=1 if c.wheels else 0,
        friction=c.body_friction, rgba=(0.8, 0.7, 0.6, 1))
    if not c.wheels:
      return
    wheel = default.add('default', dclass='wheel')
    wheel.joint.set_attributes(type='hinge', axis=(0, 1, 0),
                               damping=c.wheel_damping)
    # priority 1: the contact takes the wheel's friction, whatever the floor.
    wheel_geom = dict(contype=0, conaffinity=1, priority=1,
                      friction=c.wheel_friction, rgba=(0.15, 0.15, 0.15, 1))
    if c.wheel_solimp is not None:
      wheel_geom['solimp'] = c.wheel_solimp
    if c.wheel_shape == 'cylinder':
      # Axis along the module's lateral (y) axis, centred on the wheel body.
      half = c.wheel_width / 2
      wheel_geom.update(type='cylinder', size=(c.wheel_radius, half),
                        quat=(math.cos(math.pi / 4), math.sin(math.pi / 4),
                              0, 0))
    else:
      wheel_geom.update(type='sphere', size=(c.wheel_radius,))
    wheel.geom.set_attributes(**wheel_geom)

  def _add_runners(self, body, i: int) -> None:
    """Two massless runners under module `i`, the only floor contacts.

    Thin capsules along the module's lower edges, their lowest line at the
    capsule's (the snake rests at the same height): the module keeps the
    authors' mass and inertia, and resting on two lines the snake cannot
    roll sideways.
    """
    c = self._config
    radius = RUNNER_RADIUS_FRACTION * c.capsule_radius
    lateral = c.body_half_size[1] - radius
    z = -(c.capsule_radius - radius)
    start, end = c.capsule_span
    for side, sign in (('left', 1.0), ('right', -1.0)):
      self._belly_geoms.append(body.add(
          'geom', name=f'runner_{side}_{i}', type='capsule', size=(radius,),
          fromto=(-start, sign * lateral, z, -end, sign * lateral, z),
          contype=0, conaffinity=1, density=0, friction=c.body_friction,
          rgba=(0.3, 0.25, 0.2, 1)))

  def _add_actuator(self, name: str, joint) -> mjcf.Element:
    """Adds one joint actuator; joint torque = gear * actuator force.

    The servo is a `general` actuator, force = kp (ctrl - s q) - kv s dq
    clipped to the force limit, with s = gear for ``servo_target='length'``
    (MuJoCo's `position` actuator: ctrl is the target actuator length
    gear * q, the authors' model) and s = 1 for ``'angle'`` (ctrl is the
    target joint angle).
    """
    c = self._config
    common = dict(name=name, joint=joint, gear=(c.gear,), forcelimited=True,
                  forcerange=(-c.force_limit, c.force_limit), ctrllimited=True,
                  ctrlrange=(-c.ctrl_range, c.ctrl_range))
    if c.actuator == 'servo':
      # biasprm multiplies the actuator length gear * q and velocity.
      per_length = 1.0 if c.servo_target == 'length' else 1.0 / c.gear
      return self._mjcf_root.actuator.add(
          'general', gainprm=(c.servo_kp,),
          biasprm=(0.0, -c.servo_kp * per_length, -c.servo_kv * per_length),
          biastype='affine', **common)
    # Torque motor: ctrl is the actuator force in N.
    return self._mjcf_root.actuator.add('general', **common)

  def _build_observables(self) -> 'SnakeObservables':
    return SnakeObservables(self)

  @property
  def mjcf_model(self) -> mjcf.RootElement:
    return self._mjcf_root

  @property
  def config(self) -> SnakeConfig:
    return self._config

  @composer.cached_property
  def actuators(self) -> tuple:
    return tuple(self._actuators)

  @composer.cached_property
  def joints(self) -> tuple:
    """The yaw joints, head first."""
    return tuple(self._joints)

  @composer.cached_property
  def wheel_joints(self) -> tuple:
    return tuple(self._wheel_joints)

  @composer.cached_property
  def modules(self) -> tuple:
    """The module bodies, head (index 0) first."""
    return tuple(self._modules)

  @composer.cached_property
  def wheel_geoms(self) -> tuple:
    return tuple(self._wheel_geoms)

  @composer.cached_property
  def wheels(self) -> tuple:
    """The wheel bodies: left then right of each module, head first."""
    return tuple(self._wheels)

  @composer.cached_property
  def belly_geoms(self) -> tuple:
    """Without wheels, the runners the snake slides on: left then right
    of each module, head first.

    Empty for a wheeled snake. MuJoCo orients the first tangent of a
    capsule's floor contact along the capsule, so a contact pair's first
    friction coefficient acts along the module axis.
    """
    return tuple(self._belly_geoms)

  @composer.cached_property
  def root_body(self) -> mjcf.Element:
    return self._modules[0]

  @composer.cached_property
  def head_site(self) -> mjcf.Element:
    """The head's front tip (where joint 0 would be)."""
    return self._head_site

  @composer.cached_property
  def head_centre_site(self) -> mjcf.Element:
    """The centre of the head's box: the authors' head position."""
    return self._head_centre_site

  @composer.cached_property
  def camera_site(self) -> mjcf.Element:
    """The authors' head camera position, from which they aim at targets."""
    return self._camera_site

  @composer.cached_property
  def tail_site(self) -> mjcf.Element:
    return self._tail_site

  @composer.cached_property
  def observable_joints(self) -> tuple:
    return self.joints

  def apply_action(self, physics, action, random_state):
    """Writes `ctrl`: the only place that does. `action` is in ctrl units.

    It writes the raw array rather than `bind(...).ctrl = ...`: a binding
    write marks the physics dirty, which costs a full `mj_forward` at the
    next observation read, and ctrl does not affect any quantity computed
    before the next physics step.
    """
    del random_state
    physics.data.ctrl[physics.bind(self.actuators).element_id] = action


def _raw_feature(kind: str, elements, index: int | None = None):
  """An observable reading `physics.data.<kind>` at the elements' addresses.

  The same values as `observable.MJCFFeature(kind, elements)`, read from
  the raw array with indices looked up once per compiled physics: the
  binding's per-call synchronisation was most of the observation cost of a
  step (docs/benchmarks.md, "Speed").
  """
  address = {'qpos': 'qposadr', 'qvel': 'dofadr', 'qfrc_actuator': 'dofadr',
             'sensordata': 'adr'}[kind]
  cache: dict = {}

  def read(physics):
    data = physics.data
    if cache.get('ptr') is not data.ptr:
      adr = np.atleast_1d(np.asarray(getattr(physics.bind(elements), address),
                                     dtype=np.intp))
      cache.update(ptr=data.ptr, index=adr if index is None else adr[index])
    return getattr(data, kind)[cache['index']]
  return observable.Generic(read)


class SnakeObservables(composer.Observables):
  """Proprioception of the paper's observation (everything but v_t)."""

  @composer.observable
  def joints_pos(self):
    """phi_1..N-1, rad."""
    return _raw_feature('qpos', self._entity.joints)

  @composer.observable
  def joints_vel(self):
    """dphi_1..N-1, rad/s."""
    return _raw_feature('qvel', self._entity.joints)

  @composer.observable
  def joints_torque(self):
    """tau_1..N-1, N m: actuator torque in joint space (gear included)."""
    return _raw_feature('qfrc_actuator', self._entity.joints)

  @composer.observable
  def head_velocity(self):
    """v_1, m/s: the head module's speed along its own axis.

    Measured at the head box's centre, where the authors' velocimeter sits.
    """
    sensor = self._entity.mjcf_model.sensor.velocimeter[0]
    return _raw_feature('sensordata', sensor, index=[0])

  @property
  def proprioception(self):
    return [self.joints_pos, self.joints_vel, self.joints_torque,
            self.head_velocity]
