"""The wheeled snake of Bing et al. (IJCAI 2019), built procedurally.

The robot is a chain of identical box modules joined by yaw hinges. Every
module rides on two passive, damped wheels, so that it rolls easily along its
own axis and resists being pushed sideways: the anisotropic friction a real
snake gets from its scales. The paper fixes the module count and length, the
density, the joint range and the actuator limits; everything else it leaves
out is a named constant below, chosen by measurement (see the README, section
"Model constants").

Joint numbering: joint 1 sits between the head (module 0) and module 1,
joint ``n_modules - 1`` in front of the tail module. Observations and actions
use this order, head first.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
from dm_control import composer, mjcf
from dm_control.composer.observation import observable

# --- Fixed by the paper --------------------------------------------------
N_MODULES = 9
MODULE_LENGTH = 0.35  # m, joint-to-joint pitch.
DENSITY = 600.0  # kg/m^3, every part.
JOINT_RANGE = np.deg2rad(90.0)  # rad, symmetric yaw range.
FORCE_LIMIT = 20.0  # N, actuator force range is [-FORCE_LIMIT, FORCE_LIMIT].
GEAR = MODULE_LENGTH / 2  # m, lever arm: torque limit = 20 N * 0.175 m.

# --- Left open by the paper (documented choices) -------------------------
MODULE_WIDTH = 0.08  # m
MODULE_HEIGHT = 0.04  # m
WHEEL_RADIUS = 0.05  # m
WHEEL_TRACK = 0.20  # m, centre-to-centre distance of a module's two wheels.
WHEEL_DAMPING = 0.001  # N m s / rad, passive damping of each wheel hinge.
FRICTION = 1.0  # sliding friction coefficient, wheel on floor.
SERVO_KP = 25.0  # N / rad of position error, before the force limit.
SERVO_KV = 5.0  # N s / rad of joint speed.
WHEEL_SOLIMP = (0.99, 0.999, 0.001)  # stiff wheel contacts: see README.

ActuatorType = Literal['servo', 'torque']


@dataclasses.dataclass(frozen=True)
class SnakeConfig:
  """Every physical constant of the snake, in one place.

  The defaults are the module constants above; the task and the batched
  engine build from the same config, so they simulate the same robot.
  """

  n_modules: int = N_MODULES
  module_length: float = MODULE_LENGTH
  module_width: float = MODULE_WIDTH
  module_height: float = MODULE_HEIGHT
  density: float = DENSITY
  wheel_radius: float = WHEEL_RADIUS
  wheel_track: float = WHEEL_TRACK
  wheel_damping: float = WHEEL_DAMPING
  friction: float = FRICTION
  actuator: ActuatorType = 'servo'
  servo_kp: float = SERVO_KP
  servo_kv: float = SERVO_KV
  force_limit: float = FORCE_LIMIT
  gear: float = GEAR

  def __post_init__(self):
    if not isinstance(self.n_modules, (int, np.integer)) or self.n_modules < 2:
      raise ValueError(
          f'n_modules must be an integer >= 2, got {self.n_modules!r}.')
    if self.actuator not in ('servo', 'torque'):
      raise ValueError(
          f"actuator must be 'servo' or 'torque', got {self.actuator!r}.")
    positive = ('module_length', 'module_width', 'module_height', 'density',
                'wheel_radius', 'force_limit', 'gear')
    for name in positive:
      value = getattr(self, name)
      if not np.isfinite(value) or value <= 0:
        raise ValueError(f'{name} must be a positive number, got {value!r}.')
    non_negative = ('wheel_damping', 'friction', 'servo_kp', 'servo_kv')
    for name in non_negative:
      value = getattr(self, name)
      if not np.isfinite(value) or value < 0:
        raise ValueError(f'{name} must be >= 0, got {value!r}.')
    if self.wheel_track <= self.module_width + 2 * self.wheel_radius * 0.5:
      raise ValueError(
          f'wheel_track {self.wheel_track} leaves no room for the module body '
          f'of width {self.module_width}.')

  @property
  def n_joints(self) -> int:
    return self.n_modules - 1

  @property
  def n_wheels(self) -> int:
    return 2 * self.n_modules

  @property
  def torque_limit(self) -> float:
    """Largest joint torque in N m: force limit times gear."""
    return self.force_limit * self.gear


class Snake(composer.Robot):
  """A wheeled snake: ``n_modules`` boxes, yaw hinges, two wheels per box."""

  def _build(self, config: SnakeConfig | None = None, name: str = 'snake',
             **overrides):
    """Builds the MJCF model.

    Args:
      config: The physical constants. Defaults to `SnakeConfig()`.
      name: Model name, the namespace of every element.
      **overrides: Fields of `SnakeConfig` to change, e.g. `n_modules=5`.

    Raises:
      ValueError: A constant is out of range or an override is unknown.
    """
    config = config or SnakeConfig()
    unknown = set(overrides) - {f.name for f in dataclasses.fields(SnakeConfig)}
    if unknown:
      raise ValueError(f'Unknown snake parameters {sorted(unknown)}; valid: '
                       f'{[f.name for f in dataclasses.fields(SnakeConfig)]}.')
    self._config = dataclasses.replace(config, **overrides)
    c = self._config
    self._mjcf_root = mjcf.RootElement(model=name)
    self._make_defaults()

    half = c.module_length / 2
    z0 = c.wheel_radius  # axle height: the body is centred on its axles.
    parent = self._mjcf_root.worldbody
    self._modules, self._joints = [], []
    self._wheels, self._wheel_joints, self._wheel_geoms = [], [], []
    for i in range(c.n_modules):
      pos = (0.0, 0.0, z0) if i == 0 else (-c.module_length, 0.0, 0.0)
      body = parent.add('body', name=f'module_{i}', pos=pos)
      if i > 0:
        self._joints.append(body.add(
            'joint', name=f'joint_{i}', dclass='yaw', pos=(half, 0, 0)))
      body.add('geom', name=f'chassis_{i}', dclass='chassis')
      for side, sign in (('left', 1.0), ('right', -1.0)):
        wheel = body.add('body', name=f'wheel_{side}_{i}',
                         pos=(0, sign * c.wheel_track / 2, 0))
        self._wheels.append(wheel)
        self._wheel_joints.append(wheel.add(
            'joint', name=f'wheel_{side}_{i}', dclass='wheel'))
        self._wheel_geoms.append(wheel.add(
            'geom', name=f'wheel_{side}_{i}', dclass='wheel'))
      parent = body
      self._modules.append(body)

    head = self._modules[0]
    tail = self._modules[-1]
    self._head_site = head.add('site', name='head', pos=(half, 0, 0),
                               size=(0.01,), rgba=(1, 0.2, 0.2, 1))
    self._tail_site = tail.add('site', name='tail', pos=(-half, 0, 0),
                               size=(0.01,), rgba=(0.2, 0.2, 1, 1))
    head.add('camera', name='egocentric', pos=(half, 0, c.module_height),
             xyaxes=(0, -1, 0, 0, 0, 1), fovy=80)

    self._actuators = []
    for i, joint in enumerate(self._joints, start=1):
      self._actuators.append(self._add_actuator(f'servo_{i}', joint))

    sensor = self._mjcf_root.sensor
    sensor.add('subtreecom', name='com', body=head)
    sensor.add('framepos', name='head_pos', objtype='site', objname=self._head_site)
    sensor.add('framepos', name='tail_pos', objtype='site', objname=self._tail_site)
    sensor.add('velocimeter', name='head_vel', site=self._head_site)
    for i, joint in enumerate(self._joints, start=1):
      sensor.add('jointactuatorfrc', name=f'torque_{i}', joint=joint)

  def _make_defaults(self) -> None:
    c = self._config
    default = self._mjcf_root.default
    default.geom.density = c.density
    yaw = default.add('default', dclass='yaw')
    yaw.joint.set_attributes(type='hinge', axis=(0, 0, 1), limited=True,
                             range=(-JOINT_RANGE, JOINT_RANGE), damping=0)
    chassis = default.add('default', dclass='chassis')
    # Self-collisions are off (contype 0): only floor contacts are computed.
    chassis.geom.set_attributes(
        type='box', size=(c.module_length / 2, c.module_width / 2,
                          c.module_height / 2),
        contype=0, conaffinity=1, rgba=(0.8, 0.6, 0.2, 1))
    wheel = default.add('default', dclass='wheel')
    wheel.joint.set_attributes(type='hinge', axis=(0, 1, 0),
                               damping=c.wheel_damping)
    wheel.geom.set_attributes(
        type='sphere', size=(c.wheel_radius,), contype=0, conaffinity=1,
        priority=1, friction=(c.friction, 0.0, 0.0), condim=3,
        solimp=WHEEL_SOLIMP, rgba=(0.15, 0.15, 0.15, 1))

  def _add_actuator(self, name: str, joint) -> mjcf.Element:
    """Adds one joint actuator. Its control is in joint units (rad or N m).

    The servo is a `general` actuator so that its control is the target
    angle in radians while the gear stays the paper's 0.175 m lever:
    force = kp (target - phi) - kv dphi, clipped to the force limit, and
    joint torque = gear * force.
    """
    c = self._config
    common = dict(name=name, joint=joint, gear=(c.gear,), forcelimited=True,
                  forcerange=(-c.force_limit, c.force_limit), ctrllimited=True)
    if c.actuator == 'servo':
      return self._mjcf_root.actuator.add(
          'general', ctrlrange=(-JOINT_RANGE, JOINT_RANGE),
          gainprm=(c.servo_kp,),
          biasprm=(0.0, -c.servo_kp / c.gear, -c.servo_kv / c.gear),
          biastype='affine', **common)
    # Torque motor: control is the actuator force in N, torque = gear * force.
    return self._mjcf_root.actuator.add(
        'general', ctrlrange=(-c.force_limit, c.force_limit), **common)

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
  def root_body(self) -> mjcf.Element:
    return self._modules[0]

  @composer.cached_property
  def head_site(self) -> mjcf.Element:
    return self._head_site

  @composer.cached_property
  def tail_site(self) -> mjcf.Element:
    return self._tail_site

  @composer.cached_property
  def observable_joints(self) -> tuple:
    return self.joints

  def action_to_ctrl(self, target: np.ndarray) -> np.ndarray:
    """Clips joint targets (rad, or N m for torque motors) to the ctrl range."""
    c = self._config
    limit = JOINT_RANGE if c.actuator == 'servo' else c.force_limit
    return np.clip(target, -limit, limit)

  def apply_action(self, physics, action, random_state):
    """Writes `ctrl`: the only place that does. `action` is in ctrl units.

    It writes the raw array rather than `bind(...).ctrl = ...`: a binding
    write marks the physics dirty, which costs a full `mj_forward` at the
    next observation read, and ctrl does not affect any quantity computed
    before the next physics step.
    """
    del random_state
    physics.data.ctrl[physics.bind(self.actuators).element_id] = action


class SnakeObservables(composer.Observables):
  """Proprioception of the paper's observation (everything but v_t)."""

  @composer.observable
  def joints_pos(self):
    """phi_1..N-1, rad."""
    return observable.MJCFFeature('qpos', self._entity.joints)

  @composer.observable
  def joints_vel(self):
    """dphi_1..N-1, rad/s."""
    return observable.MJCFFeature('qvel', self._entity.joints)

  @composer.observable
  def joints_torque(self):
    """tau_1..N-1, N m: actuator torque in joint space (gear included)."""
    return observable.MJCFFeature('qfrc_actuator', self._entity.joints)

  @composer.observable
  def head_velocity(self):
    """v_1, m/s: the head module's speed along its own axis."""
    sensor = self._entity.mjcf_model.sensor.velocimeter[0]
    return observable.MJCFFeature('sensordata', sensor, index=[0])

  @property
  def proprioception(self):
    return [self.joints_pos, self.joints_vel, self.joints_torque,
            self.head_velocity]
