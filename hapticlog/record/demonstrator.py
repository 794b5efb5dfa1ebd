"""A simulated human demonstrator for the wiping task (paper Sec. IV-C-2), see docs/demonstrator.md.

The paper's demonstrator wipes the table in circles for 20 s, "exerting as much force as possible in
the normal direction while maintaining a smooth motion", with less force for a stiff or rough sponge.
This model does the same through what it feels, never through the sponge's parameters:

* it holds still for `settle_time`, then lowers the sponge until it feels contact and remembers where that happened (z_c);
* it estimates the stiffness online from force vs. depth (least-squares slope of F = k d + b), and the
  friction from the ratio of tangential to normal force while sliding,
  mu_hat = (sum |F_t| + w0 mu0) / (sum F_n + w0), both with weak priors;
* it wants the normal force F* = 1 / (1/F_k + 1/F_mu) with F_k = F_max (k_ref/k_hat)^alpha (less for
  a stiff sponge) and F_mu = F_drag / mu_hat (bounded drag for a rough one), low-passed;
* an admittance loop sets the press depth from the felt force: d += dt g (F_ref - F_n) / k_hat,
  rate-limited, with F_ref = F* ramped in smoothly (smoothstep) after contact;
* the hand moves in a circle (radius and angular speed ramped in from the centre), with seeded
  physiological tremor (8-12 Hz, sub-millimetre) and slow phase/radius jitter, all switchable off.

`demonstrate(robot, config)` runs it through the robot's kinaesthetic mode for 2000 frames (20 s at
100 Hz) and returns the `wipe` episode: state = measured end-effector xyz, action = the same (what
the human moved), force = measured wrench.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from hapticlog.episode import FPS, PHASES, WIPE_FRAMES, WRENCH_NAMES, Episode, xyz
from hapticlog.errors import HapticlogError
from hapticlog.limits import ABOVE_TABLE, BELOW_TABLE, SafetyLimits
from hapticlog.sponges import STIFFNESS_RANGE
from hapticlog.workspace import TABLE_HALF_EXTENTS

if TYPE_CHECKING:
    from hapticlog.robots.protocol import Follower, KinaestheticRobot

_DT = 1.0 / FPS


@dataclasses.dataclass
class DemonstratorConfig:
    # Circle.
    radius: float = 0.05  # m
    period: float = 5.0  # s per revolution
    centre: tuple[float, float] | None = None  # world xy; None = where the hand starts
    clockwise: bool = False
    # Approach and contact.
    settle_time: float = 0.3  # s holding still at the start (the hand takes the arm), before descending
    approach_speed: float = 0.03  # m/s, descending until contact is felt
    contact_threshold: float = 0.3  # N
    max_approach: float = 0.08  # m of descent before giving up
    ramp_time: float = 2.0  # s, force and circle ramp-in after contact
    # Force preference F* = 1 / (1/F_k + 1/F_mu).
    f_max: float = 10.0  # N, wanted on a sponge of the reference stiffness (with no friction limit)
    k_ref: float = 400.0  # N/m, felt stiffness for which F_k = f_max
    alpha: float = 0.5  # stiffness exponent: F_k = f_max * (k_ref / k_hat) ** alpha
    f_drag: float = 8.0  # N, tangential drag the demonstrator is willing to push against
    target_tau: float = 0.5  # s, low-pass of F* (deliberate, smooth changes)
    # Priors of the online estimates (used until there is evidence).
    k_prior: float = 1000.0  # N/m
    mu_prior: float = 1.0
    mu_prior_weight: float = 20.0  # N*frames of pseudo-evidence for mu_prior
    min_slide_speed: float = 0.01  # m/s, friction samples only while sliding
    max_sample_speed: float = 0.002  # m/s, stiffness samples only while the depth changes slowly
    min_depth_spread: float = 0.0001  # m, std of depth needed before the affine stiffness fit is used
    # Admittance loop on the press depth.
    gain: float = 5.0  # 1/s
    max_depth_rate: float = 0.02  # m/s
    max_depth: float = 0.035  # m below the contact height
    # Human-like variability (seeded); `variability=False` gives the ideal, repeatable motion.
    variability: bool = True
    seed: int = 0
    tremor_xy: float = 0.0002  # m amplitude, 8-12 Hz
    tremor_z: float = 0.00005  # m amplitude
    speed_jitter: float = 0.05  # relative, slow (0.1-0.3 Hz)
    radius_jitter: float = 0.03  # relative, slow
    # Optional (off by default; the lab demonstrator, hapticlog.record.lab_demonstrator, turns them on).
    force_jitter: float = 0.0  # log-std of a per-demonstration multiplier on F* (clipped at 2 sigma)
    speed_friction_exponent: float = 0.0  # angular speed x (speed_mu_ref / mu_hat) ** exponent
    speed_mu_ref: float = 1.0

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def reach(self) -> float:
        """Farthest the hand gets from the circle's centre in x or y, m (jitter and tremor included)."""
        return self.radius * (1.0 + self.radius_jitter) + math.sqrt(3.0) * self.tremor_xy


# What each option accepts: a physical range (low, high, unit, why), an open end marked by a round
# bracket in the message. The model needs a positive time, speed, force or stiffness wherever it
# divides by one or integrates with it; the upper ends are what a person wiping a table could do
# (and what a replay of the demonstration may do: hapticlog.limits), so a typo such as
# max_approach=1e9 is refused instead of descending for ever. `centre` and the circle's fit on the
# table are checked where the hand starts (check_wipe). Documented in docs/demonstrator.md.
_SPEED, _FORCE = SafetyLimits.max_speed, SafetyLimits.max_force  # a replay's default limits
_TABLE = max(TABLE_HALF_EXTENTS)
_SPONGES_K = f"the sponges' stiffness range, {STIFFNESS_RANGE[0]:g}-{STIFFNESS_RANGE[1]:g} N/m"
RANGES: dict[str, tuple[str, float, float, str, str]] = {
    # name: (open/closed ends "(]" etc., low, high, unit, why)
    "radius": ("(]", 0.0, _TABLE, "m", "no larger circle fits on the table"),
    "period": ("(]", 0.0, 60.0, "s", "a slower circle draws under a third of a turn in the 20 s wipe"),
    "settle_time": ("[]", 0.0, 5.0, "s", "a longer pause leaves under 15 s of the 20 s wipe"),
    "approach_speed": ("(]", 0.0, _SPEED, "m/s", "a replay's speed limit (hapticlog.limits)"),
    "contact_threshold": ("(]", 0.0, 5.0, "N", "a hand feels contact well before 5 N"),
    "max_approach": ("(]", 0.0, ABOVE_TABLE, "m", "the replay box reaches no higher above the table"),
    "ramp_time": ("(]", 0.0, 10.0, "s", "half the 20 s wipe"),
    "f_max": ("(]", 0.0, _FORCE, "N", "a replay's force limit (hapticlog.limits)"),
    "k_ref": ("[]", *STIFFNESS_RANGE, "N/m", _SPONGES_K),
    "alpha": ("[]", 0.0, 2.0, "", "at most quadratic in the stiffness ratio"),
    "f_drag": ("(]", 0.0, _FORCE, "N", "a replay's force limit (hapticlog.limits)"),
    "target_tau": ("[]", 0.0, 5.0, "s", "a slower filter never settles within the wipe"),
    "k_prior": ("[]", STIFFNESS_RANGE[0] / 10, STIFFNESS_RANGE[1] * 10, "N/m", f"ten times beyond {_SPONGES_K}"),
    "mu_prior": ("(]", 0.0, 10.0, "", "the sponges' friction is 0.2-8"),
    "mu_prior_weight": ("(]", 0.0, 1000.0, "N*frames", "10 s of evidence at 1 N"),
    "min_slide_speed": ("[]", 0.0, _SPEED, "m/s", "a replay's speed limit (hapticlog.limits)"),
    "max_sample_speed": ("(]", 0.0, _SPEED, "m/s", "a replay's speed limit (hapticlog.limits)"),
    "min_depth_spread": ("[]", 0.0, BELOW_TABLE, "m", "the sponge's thickness"),
    "gain": ("(]", 0.0, 100.0, "1/s", "above the 100 Hz loop rate one step overshoots"),
    "max_depth_rate": ("(]", 0.0, _SPEED, "m/s", "a replay's speed limit (hapticlog.limits)"),
    "max_depth": ("(]", 0.0, BELOW_TABLE, "m", "the sponge's thickness"),
    "tremor_xy": ("[]", 0.0, 0.002, "m", "ten times the 0.2 mm of physiological tremor"),
    "tremor_z": ("[]", 0.0, 0.002, "m", "ten times the 0.2 mm of physiological tremor"),
    "speed_jitter": ("[)", 0.0, 1.0, "", "a relative jitter of 100 % would reverse the circle"),
    "radius_jitter": ("[)", 0.0, 1.0, "", "a relative jitter of 100 % would collapse the circle"),
    "force_jitter": ("[]", 0.0, 1.0, "", "a log-std of 1 already scales the force by up to e^2"),
    "speed_friction_exponent": ("[]", 0.0, 2.0, "", "slower on a rougher sponge, at most quadratically"),
    "speed_mu_ref": ("(]", 0.0, 10.0, "", "the sponges' friction is 0.2-8"),
}
_FLAGS = ("clockwise", "variability")


def _refuse(name: str, value: object, expected: str) -> None:
    raise HapticlogError(f"demonstrator option {name}={value!r}: expected {expected}")


def range_text(name: str) -> str:
    """`a number in (0, 60] N (the force the limit of a replay ...)`: what option `name` accepts."""
    ends, lo, hi, unit, why = RANGES[name]
    return f"a number in {ends[0]}{lo:g}, {hi:g}{ends[1]}{' ' + unit if unit else ''} ({why})"


def _in_range(name: str, value: float) -> bool:
    ends, lo, hi, _, _ = RANGES[name]
    above = value > lo if ends[0] == "(" else value >= lo
    below = value < hi if ends[1] == ")" else value <= hi
    return above and below


def check_config(c: DemonstratorConfig) -> None:
    """Refuse (HapticlogError naming the option) a value the demonstrator cannot wipe with: wrong
    type, NaN/inf, outside the option's physical range (RANGES), or a motion a replay of the
    demonstration could never pass (faster than, or pressing harder than, hapticlog.replay.safety's
    default limits)."""
    for name in RANGES:
        value = getattr(c, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            _refuse(name, value, "a finite number")
        if not _in_range(name, value):
            _refuse(name, value, range_text(name))
    for name in _FLAGS:
        if not isinstance(getattr(c, name), bool):
            _refuse(name, getattr(c, name), "true or false")
    if isinstance(c.seed, bool) or not isinstance(c.seed, int) or c.seed < 0:
        _refuse("seed", c.seed, "an integer >= 0")
    if c.centre is not None and not (
        len(c.centre) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in c.centre)
    ):
        _refuse("centre", c.centre, "two finite numbers x,y in m, e.g. centre=0.55,0.0, or null")


def check_wipe(c: DemonstratorConfig, start_xy: tuple[float, float], footprint_half_xy: tuple[float, float]) -> None:
    """Refuse, before anything moves, a wiping circle that would take the sponge (half-extents
    `footprint_half_xy` around the tool centre) over the edge of the table (hapticlog.workspace),
    or that moves faster than a replay may. The circle is centred on `c.centre`, or on
    `start_xy`, where the hand takes the arm."""
    from hapticlog.limits import SafetyLimits
    from hapticlog.workspace import TABLE_CENTRE_XY, TABLE_HALF_EXTENTS

    centre = tuple(float(v) for v in (c.centre if c.centre is not None else start_xy))
    # the largest reach that keeps the sponge on the table along each axis
    room = min(
        min(
            centre[i] - (TABLE_CENTRE_XY[i] - TABLE_HALF_EXTENTS[i]),
            TABLE_CENTRE_XY[i] + TABLE_HALF_EXTENTS[i] - centre[i],
        )
        - footprint_half_xy[i]
        for i in range(2)
    )
    if c.reach <= room:
        speed = 2 * math.pi * c.reach * (1 + c.speed_jitter) / c.period
        if speed > SafetyLimits.max_speed:
            _refuse(
                "period",
                c.period,
                f"a circle no faster than {SafetyLimits.max_speed:g} m/s, the speed limit of a "
                f"replay; with radius={c.radius:g} the hand would move at {speed:.3g} m/s",
            )
        return
    table = ", ".join(
        f"{'xy'[i]} in [{TABLE_CENTRE_XY[i] - TABLE_HALF_EXTENTS[i]:.2f}, {TABLE_CENTRE_XY[i] + TABLE_HALF_EXTENTS[i]:.2f}] m"
        for i in range(2)
    )
    shown = [round(v, 3) + 0.0 for v in centre]  # to the mm, and + 0.0 turns -0.0 into 0.0
    where = f"centred at ({shown[0]:.3f}, {shown[1]:.3f}) m"
    if room <= 0:
        _refuse("centre", c.centre, f"a point where the sponge fits on the table ({table}); {where} it does not")
    max_radius = (room - math.sqrt(3.0) * c.tremor_xy) / (1.0 + c.radius_jitter)
    _refuse(
        "radius",
        c.radius,
        f"at most {max_radius:.3f} m: the wiping circle {where} would take the sponge off the table ({table})",
    )


def _smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


class SimulatedDemonstrator:
    """The hand: `__call__(observation) -> (x, y, z)` once per 10 ms frame (a kinaesthetic follower)."""

    def __init__(self, config: DemonstratorConfig, start_xyz: npt.ArrayLike) -> None:
        self.cfg = c = config
        self.start = np.asarray(start_xyz, dtype=float).copy()
        self.centre = np.array(c.centre if c.centre is not None else self.start[:2], dtype=float)
        self.hand = self.start.copy()
        self.frame = 0
        self.z_contact: float | None = None
        self.t_contact = 0.0
        self.depth_cmd = 0.0
        self.theta = 0.0
        self.f_target: float | None = None  # low-passed F*
        self.f_ref = 0.0
        self._n = 0  # stiffness least squares over contact frames
        self._sd = self._sf = self._sfd = self._sdd = 0.0
        self._sft = self._sfn = 0.0  # friction evidence
        self._prev_xy: npt.NDArray[np.float64] | None = None
        self._armed = False
        self._prev_z: float | None = None
        rng = np.random.default_rng(c.seed)
        on = 1.0 if c.variability else 0.0
        # Tremor: three sinusoids per axis at random 8-12 Hz frequencies and phases.
        self._trem_f = rng.uniform(8.0, 12.0, size=(3, 3))
        self._trem_p = rng.uniform(0, 2 * math.pi, size=(3, 3))
        self._trem_a = on * np.array([c.tremor_xy, c.tremor_xy, c.tremor_z])[:, None] / math.sqrt(3)
        self._slow_f = rng.uniform(0.1, 0.3, size=2)
        self._slow_p = rng.uniform(0, 2 * math.pi, size=2)
        self._jit = on * np.array([c.speed_jitter, c.radius_jitter])
        # Drawn after everything above, so the streams of configs without force jitter are unchanged.
        self._force_scale = math.exp(on * c.force_jitter * float(np.clip(rng.standard_normal(), -2.0, 2.0)))

    # -- what the demonstrator feels ------------------------------------------------------------
    @property
    def k_hat(self) -> float:
        """Slope of force vs. depth, F = k d + b (the offset b absorbs where exactly contact was
        detected); through the origin while the depth has not varied enough; else the prior."""
        n, sd, sf, sdd, sdf = self._n, self._sd, self._sf, self._sdd, self._sfd
        if n > 10:
            var = sdd / n - (sd / n) ** 2
            if var > self.cfg.min_depth_spread**2:
                return max((sdf / n - sd * sf / n**2) / var, 1.0)
        return sdf / sdd if sdd > 0 else self.cfg.k_prior

    @property
    def mu_hat(self) -> float:
        c = self.cfg
        return (self._sft + c.mu_prior_weight * c.mu_prior) / (self._sfn + c.mu_prior_weight)

    def preferred_force(self) -> float:
        c = self.cfg
        f_k = c.f_max * (c.k_ref / max(self.k_hat, 1.0)) ** c.alpha
        f_mu = c.f_drag / max(self.mu_hat, 1e-3)
        force: float = self._force_scale / (1.0 / f_k + 1.0 / f_mu)
        return force

    def __call__(self, obs: dict[str, Any]) -> tuple[float, float, float]:
        c = self.cfg
        t = self.frame * _DT
        self.frame += 1
        pos = xyz(obs)
        fn = obs["fz"]
        ft = math.hypot(obs["fx"], obs["fy"])

        if self.z_contact is None:
            if t < c.settle_time:
                return self._out(t, self.hand)
            if not self._armed:  # feel free air first (the arm may still be settling after the lift)
                self._armed = fn < 0.5 * c.contact_threshold
            if self._armed and fn > c.contact_threshold:
                self.z_contact = float(pos[2])
                self.t_contact = t
                self.depth_cmd = max(self.z_contact - self.hand[2], 0.0)
            else:
                self.hand[2] -= c.approach_speed * _DT
                if self.start[2] - self.hand[2] > c.max_approach:
                    raise HapticlogError(f"demonstrator felt no contact within {c.max_approach * 1000:.0f} mm")
                return self._out(t, self.hand)

        # Feel: stiffness from force vs. depth, friction from tangential/normal force while sliding.
        depth = self.z_contact - pos[2]
        vz = 0.0 if self._prev_z is None else (pos[2] - self._prev_z) / _DT
        self._prev_z = float(pos[2])
        # Quasi-static samples only: while the depth changes fast, contact damping adds force.
        if fn > c.contact_threshold and abs(vz) < c.max_sample_speed:
            self._n += 1
            self._sd += depth
            self._sf += fn
            self._sfd += fn * depth
            self._sdd += depth * depth
        if self._prev_xy is not None and fn > c.contact_threshold:
            speed = float(np.linalg.norm(pos[:2] - self._prev_xy)) / _DT
            if speed > c.min_slide_speed:
                self._sft += ft
                self._sfn += fn
        self._prev_xy = pos[:2].copy()

        # Decide: preferred force (low-passed), ramped in.
        f_star = self.preferred_force()
        a = _DT / (c.target_tau + _DT)
        self.f_target = f_star if self.f_target is None else self.f_target + a * (f_star - self.f_target)
        ramp = _smoothstep((t - self.t_contact) / c.ramp_time)
        self.f_ref = ramp * self.f_target

        # Act: admittance on the depth, circle in the plane.
        step = c.gain * _DT * (self.f_ref - fn) / max(self.k_hat, 1.0)
        lim = c.max_depth_rate * _DT
        self.depth_cmd = min(max(self.depth_cmd + min(max(step, -lim), lim), 0.0), c.max_depth)
        slow = np.sin(2 * math.pi * self._slow_f * t + self._slow_p) * self._jit
        omega = (2 * math.pi / c.period) * (1.0 + slow[0]) * (-1.0 if c.clockwise else 1.0)
        omega *= (c.speed_mu_ref / max(self.mu_hat, 1e-3)) ** c.speed_friction_exponent  # x 1.0 at 0
        self.theta += omega * ramp * _DT
        r = c.radius * ramp * (1.0 + slow[1])
        self.hand[0] = self.centre[0] + r * math.cos(self.theta)
        self.hand[1] = self.centre[1] + r * math.sin(self.theta)
        self.hand[2] = self.z_contact - self.depth_cmd
        return self._out(t, self.hand)

    def _out(self, t: float, hand: npt.NDArray[np.float64]) -> tuple[float, float, float]:
        trem = (self._trem_a * np.sin(2 * math.pi * self._trem_f * t + self._trem_p)).sum(axis=1)
        return float(hand[0] + trem[0]), float(hand[1] + trem[1]), float(hand[2] + trem[2])


def record_kinaesthetic(robot: KinaestheticRobot, follower: Follower | None = None) -> Episode:
    """Read 2000 frames (20 s at 100 Hz, phase `wipe`) from a robot in kinaesthetic mode.

    On a real arm `follower` is None: the driver's gravity-compensation mode is switched on and a
    person moves the arm. On the simulated arm the follower is the demonstrator model. The
    measured position is recorded as both state and action (what the hand moved)."""
    force = np.empty((WIPE_FRAMES, 6))
    state = np.empty((WIPE_FRAMES, 3))
    if follower is None:
        robot.start_kinaesthetic()
    else:
        robot.start_kinaesthetic(follower)
    try:
        for i in range(WIPE_FRAMES):
            obs = robot.get_observation()
            state[i] = xyz(obs)
            force[i] = [obs[k] for k in WRENCH_NAMES]
    finally:
        robot.stop_kinaesthetic()
    return Episode(force, state, state.copy(), np.full(WIPE_FRAMES, PHASES.index("wipe")))


def demonstrate(robot: KinaestheticRobot, config: DemonstratorConfig | None = None) -> Episode:
    """Record one 2000-frame `wipe` demonstration by the simulated demonstrator through the
    robot's kinaesthetic mode. Starts from wherever the arm is (after `explore`, lifted clear
    above the explored spot)."""
    config = config or DemonstratorConfig()
    from hapticlog.robots.protocol import KinaestheticRobot, is_a

    if not is_a(robot, KinaestheticRobot):
        raise HapticlogError(f"{robot} has no kinaesthetic mode to record a demonstration with")
    obs = robot.get_observation()
    hand = SimulatedDemonstrator(config, xyz(obs))
    episode = record_kinaesthetic(robot, hand)
    robot.demonstrator = hand  # type: ignore[attr-defined]  # for inspection (estimates felt); harmless on any robot object
    return episode
