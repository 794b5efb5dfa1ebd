"""The lab sponge: a non-linear viscoelastic foam pad with stick-slip friction (docs/lab.md).

Normal force, per contact point j of the face (N_POINTS points sharing the face area):

    E_j   = (F_ref / (g N)) (d_j / d_ref)^n              instantaneous elastic force, d_j >= 0 depth
    F_j   = g E_j + h_j + lambda E_j d'_j,   F_j >= 0      (no adhesion)
    h_j'  = -h_j / tau + (1 - g) E_j'                    standard linear solid (Fung's quasi-linear
                                                          viscoelasticity on the power law)

so a step to depth d0 relaxes as F(t) = (F_ref/g)(d0/d_ref)^n (g + (1 - g) exp(-t/tau)), a slow press
follows F_ref (d/d_ref)^n, and lambda E d' is Hunt-Crossley damping (vanishes at zero depth).
h is advanced exactly for E linear within a sample: h <- a h + (1 - g) (1 - a) tau/dt dE, a = e^(-dt/tau).

Friction, one shear state s (2-vector, the foam's tangential deflection under the tool; elasto-plastic
model after Dupont et al. 2002) with the Stribeck curve mu(v) = mu_k + (mu_s - mu_k) exp(-(v/v_s)^2):

    stick: s += v dt;  F_t = -mu_s F_n s / delta        (elastic up to the breakaway deflection delta)
    breakaway when |s| >= delta;  slip: s = delta (mu(|v|)/mu_s) v/|v|,  so F_t = -mu(|v|) F_n v/|v|
    re-stick when |v| < v_stick or the tool reverses (v . s <= 0)

The force therefore peaks at mu_s F_n when sliding starts (and after every reversal), then drops to
mu(v) F_n, mu(v) < mu_s for v > 0: static > kinetic.

The sim sponge (hapticlog.sponges.Sponge) maps to a lab sponge monotonically: F_ref = 4 k d_ref (the
relaxed force at d_ref equals the sim sponge's, whose felt stiffness is 4 k, docs/simulation.md);
mu_k = lateral friction x the trial's friction scale, mu_s = STATIC_OVER_KINETIC mu_k. So the grid
order (k3 stiffer than k2, f3 rougher than f2) is kept.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
from scipy import signal

from hapticlog.sponges import Sponge

# Fixed in advance from the sources in docs/lab.md; none is fitted to any result.
REFERENCE_DEPTH = 0.010  # m, where the lab sponge's relaxed force equals the sim sponge's
SIM_EFFECTIVE_STIFFNESS = 4.0  # the sim sponge feels 4 k (4 contact points, docs/simulation.md)
FORCE_EXPONENT = 1.4  # n, middle of the 1.3-1.5 reported for foams / Hunt-Crossley contacts
RELAXATION_TAU = 1.0  # s, middle of the 0.5-2 s of polyurethane foam relaxation
RELAXED_FRACTION = 0.75  # g: relaxed / instantaneous modulus
HC_DAMPING = 0.48  # s/m, lambda = 3 alpha / 2, alpha = 0.32 s/m (Hunt & Crossley's upper value)
STATIC_OVER_KINETIC = 1.25  # mu_s / mu_k
STRIBECK_VELOCITY = 0.01  # m/s
BREAKAWAY_DEFLECTION = 0.001  # m, delta: tangential deflection of the pad at breakaway
STICK_SPEED = 0.001  # m/s, below this a slipping contact sticks again


@dataclasses.dataclass(frozen=True)
class LabSponge:
    f_ref: float  # N, relaxed force at REFERENCE_DEPTH over the whole face
    mu_k: float
    mu_s: float
    n: float = FORCE_EXPONENT
    tau: float = RELAXATION_TAU
    g: float = RELAXED_FRACTION
    hc_damping: float = HC_DAMPING
    v_stribeck: float = STRIBECK_VELOCITY
    delta: float = BREAKAWAY_DEFLECTION
    d_ref: float = REFERENCE_DEPTH

    @classmethod
    def from_sponge(cls, sponge: Sponge, friction_scale: float = 1.0) -> LabSponge:
        mu_k = sponge.lateral_friction * friction_scale
        return cls(
            f_ref=SIM_EFFECTIVE_STIFFNESS * sponge.stiffness * REFERENCE_DEPTH,
            mu_k=mu_k,
            mu_s=STATIC_OVER_KINETIC * mu_k,
        )

    def relaxed_force(self, depth: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Equilibrium (fully relaxed) normal force of the whole face at a uniform depth."""
        force: npt.NDArray[np.float64] = self.f_ref * (np.maximum(depth, 0.0) / self.d_ref) ** self.n
        return force

    def instant_force(self, depth: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return self.relaxed_force(depth) / self.g

    def mu(self, speed: float) -> float:
        return self.mu_k + (self.mu_s - self.mu_k) * math.exp(-((speed / self.v_stribeck) ** 2))


class ContactModel:
    """The pad on the table, advanced one sample (dt) at a time; state: h per point, shear s."""

    def __init__(self, sponge: LabSponge, n_points: int, dt: float) -> None:
        self.sponge = sponge
        self.n_points = n_points
        self.dt = dt
        self._a = math.exp(-dt / sponge.tau)
        self._b = (1.0 - sponge.g) * (1.0 - self._a) * sponge.tau / dt
        self._scale = sponge.f_ref / (sponge.g * n_points)
        self._h_num, self._h_den = np.array([self._b]), np.array([1.0, -self._a])
        self.reset()

    def reset(self) -> None:
        self.h = np.zeros(self.n_points)
        self._d = np.zeros(self.n_points)  # the last sample's depths (its E is a function of them)
        self._shear = (0.0, 0.0)
        self.slipping = False

    @property
    def shear(self) -> npt.NDArray[np.float64]:
        return np.array(self._shear)

    def normal_forces(self, depth: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Per-point normal force for per-point depths (m) at the next sample, shape (n_points,), or
        at the next k samples at once, shape (k, n_points) (one row per sample, oldest first)."""
        s = self.sponge
        d = np.maximum(depth, 0.0)
        # the previous sample's depths, then the new ones: E of all, and the steps in E and d
        rows = np.concatenate((self._d[None], d if d.ndim > 1 else d[None]))
        e_all = self._scale * (rows / s.d_ref) ** s.n
        e = e_all[1:]
        # h_i = a h_(i-1) + b (E_i - E_(i-1)) over the k samples: lfilter computes each step as
        # b x_i + a h_(i-1), the same two products and one sum as the recursion (bit for bit). With
        # two denominator terms the public function hands its arguments unchanged to the kernel the
        # lab called directly before (scipy.signal._sigtools._linear_filter), so the numbers are that
        # kernel's; its checks cost ~8 us a call, ~5 % of a lab frame (docs/benchmarks.md).
        h = signal.lfilter(self._h_num, self._h_den, e - e_all[:-1], axis=0, zi=self._a * self.h[None])[0]
        f = s.g * e + h + s.hc_damping * e * (rows[1:] - rows[:-1]) / self.dt
        self.h, self._d = h[-1], rows[-1]
        force: npt.NDArray[np.float64] = np.maximum(f if d.ndim > 1 else f[0], 0.0)
        return force

    def friction(self, normal: npt.ArrayLike, velocity: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Tangential force (xy) of the table on the pad for the total normal force and the tool
        velocity: one sample (normal a float; shape (2,)) or k consecutive samples at one velocity
        (normal shape (k,); shape (k, 2))."""
        # Plain floats: numpy's per-call overhead on 2-vectors dominated the whole lab scene.
        s = self.sponge
        vx, vy = float(velocity[0]), float(velocity[1])
        speed = math.hypot(vx, vy)
        sx, sy = self._shear
        slipping = self.slipping
        out = []
        for fn in np.atleast_1d(normal).tolist():
            if fn <= 0.0:
                sx, sy, slipping = 0.0, 0.0, False
                out.append((0.0, 0.0))
                continue
            if slipping and (speed < STICK_SPEED or vx * sx + vy * sy <= 0.0):
                slipping = False
            if not slipping:
                sx, sy = sx + vx * self.dt, sy + vy * self.dt
                slipping = math.hypot(sx, sy) >= s.delta and speed > 0.0
            if slipping:
                ratio = s.delta * (s.mu(speed) / s.mu_s)
                sx, sy = ratio * vx / speed, ratio * vy / speed
            scale = -s.mu_s * fn
            out.append((scale * sx / s.delta, scale * sy / s.delta))
        self._shear, self.slipping = (sx, sy), slipping
        return np.array(out) if np.ndim(normal) else np.array(out[0])
