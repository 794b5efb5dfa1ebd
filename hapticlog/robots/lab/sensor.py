"""The lab's wrist F/T sensor: what a real strain-gauge sensor adds to the true contact wrench.

Per sample, at the sensor's own rate r (a divisor of SAMPLE_HZ), per axis i (docs/lab.md, sources):

    y_k = q * round((C w_k + b_e + delta_e t_k + n_k) / q),     n_k ~ N(0, sigma_i^2) iid

* C = I + E: cross-axis coupling, E_ij ~ U(-c, c) off the diagonal within the force block and within
  the torque block; fixed for one physical sensor (drawn once per robot seed);
* b_e: bias at the start of the episode, removed by taring in free air (the residual of that tare
  is the per-episode tare offset; the robot tares on the reading, see hapticlog.robots.lab.scene);
* delta_e: drift rate per episode, N(0, drift_i^2), t_k seconds since the episode started;
* q: quantisation step (the sensor's output resolution).

Then, to reach the 100 Hz control rate: if r > 100 Hz, a causal Butterworth low-pass
(`scipy.signal.butter`, second-order sections, state carried across frames with `sosfilt`) and the
last filtered sample of each 10 ms period (decimation); at r = 100 Hz the sensor's own sample.
The level `none` passes the true wrench through at 100 Hz.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
from scipy import signal

from hapticlog.episode import FPS
from hapticlog.errors import HapticlogError

SAMPLE_HZ = 1000  # the lab's contact/sensor clock: every sensor rate divides it


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    name: str
    rate_hz: int  # the sensor's own sampling rate
    noise_std: tuple[float, ...]  # white noise per sample: fx fy fz (N), tx ty tz (N m)
    quantum: tuple[float, ...]  # output resolution, same units
    bias_std: tuple[float, ...]  # per-episode bias before taring (removed by the tare)
    drift_std: tuple[float, ...]  # per-episode drift rate, units per second
    coupling: float  # bound of the off-diagonal cross-axis terms
    cutoff_hz: float | None = None  # Butterworth low-pass before decimation (None: no filter)
    filter_order: int = 4


# ATI Gamma SI-130-10 on a Net F/T box: resolution 1/40 N (fx, fy), 1/20 N (fz), 1/800 N m; sampled
# here at 1 kHz (the Net F/T streams at up to 7 kHz). Noise std = one resolution step, bias a few
# steps of thermal zero shift, drift and coupling see docs/lab.md.
LAB_GRADE = SensorSpec(
    name="lab_grade",
    rate_hz=1000,
    noise_std=(1 / 40, 1 / 40, 1 / 20, 1 / 800, 1 / 800, 1 / 800),
    quantum=(1 / 40, 1 / 40, 1 / 20, 1 / 800, 1 / 800, 1 / 800),
    bias_std=(0.5, 0.5, 1.0, 0.02, 0.02, 0.02),
    drift_std=(0.002, 0.002, 0.004, 0.0001, 0.0001, 0.0001),
    coupling=0.01,
    cutoff_hz=40.0,
)
# Robotiq FT 300: streams at 100 Hz as 16-bit integers of F x 100 and M x 1000 (quantum 0.01 N,
# 0.001 N m); signal noise 0.1 N, 0.005 N m (datasheet); drift and coupling see docs/lab.md.
LOW_COST = SensorSpec(
    name="low_cost",
    rate_hz=100,
    noise_std=(0.1, 0.1, 0.1, 0.005, 0.005, 0.005),
    quantum=(0.01, 0.01, 0.01, 0.001, 0.001, 0.001),
    bias_std=(2.0, 2.0, 4.0, 0.1, 0.1, 0.1),
    drift_std=(0.01, 0.01, 0.02, 0.0005, 0.0005, 0.0005),
    coupling=0.02,
)
LEVELS: dict[str, SensorSpec | None] = {"none": None, "lab_grade": LAB_GRADE, "low_cost": LOW_COST}


def sensor_spec(level: str) -> SensorSpec | None:
    if level not in LEVELS:
        raise HapticlogError(f"unknown sensor level {level!r}; choose one of {', '.join(LEVELS)}")
    return LEVELS[level]


def coupling_matrix(spec: SensorSpec, rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """C = I + E, E_ij ~ U(-c, c) off the diagonal of the force and of the torque block."""
    c = np.eye(6)
    for block in (slice(0, 3), slice(3, 6)):
        e = rng.uniform(-spec.coupling, spec.coupling, size=(3, 3))
        np.fill_diagonal(e, 0.0)
        c[block, block] += e
    return c


class FTSensor:
    """Stateful sensor stream. `frame(truth)` takes the true wrench at SAMPLE_HZ over one control
    period, shape (SAMPLE_HZ // FPS, 6), and returns the 100 Hz reading at the period's end."""

    def __init__(self, spec: SensorSpec | None, coupling: npt.NDArray[np.float64] | None = None) -> None:
        self.spec = spec
        if spec is None:
            return
        if SAMPLE_HZ % spec.rate_hz or spec.rate_hz % FPS:
            raise ValueError(f"sensor rate {spec.rate_hz} Hz must divide {SAMPLE_HZ} and be a multiple of {FPS}")
        self.coupling = np.eye(6) if coupling is None else np.asarray(coupling, dtype=float)
        self._stride = SAMPLE_HZ // spec.rate_hz
        self._sigma = np.asarray(spec.noise_std)
        self._q = np.asarray(spec.quantum)
        self._sos = None
        if spec.cutoff_hz is not None and spec.rate_hz > FPS:
            self._sos = signal.butter(spec.filter_order, spec.cutoff_hz, fs=spec.rate_hz, output="sos")
        self.start_episode(np.random.default_rng(0))

    def start_episode(self, rng: np.random.Generator) -> None:
        """New bias and drift rate, clock to zero, filter state to rest at the first sample."""
        if self.spec is None:
            return
        s = self.spec
        self._rng = rng
        self.bias = rng.normal(0.0, s.bias_std)
        self.drift = rng.normal(0.0, s.drift_std)
        self._k = 0  # samples at SAMPLE_HZ since the episode started
        self._zi = None

    def raw(self, truth: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """The sensor's own samples (rate_hz) for true wrench samples at SAMPLE_HZ, shape (n, 6):
        coupling, bias, drift, white noise, quantisation. Advances the clock."""
        truth = np.atleast_2d(truth)
        n = len(truth)
        ends: npt.NDArray[np.int_] = np.arange(self._k + 1, self._k + n + 1)  # each sample's end, in SAMPLE_HZ ticks
        self._k += n
        if self._stride > 1:  # the sensor samples at the end of each of its periods
            first = -int(ends[0]) % self._stride  # the first end that is a multiple of the stride
            ends, truth = ends[first :: self._stride], truth[first :: self._stride]
        t = ends / SAMPLE_HZ
        y = truth @ self.coupling.T + self.bias + t[:, None] * self.drift
        # standard_normal draws what normal(0, 1) does from the same stream, minus its broadcasting
        y = y + self._rng.standard_normal(size=y.shape) * self._sigma
        # what np.round does at 0 decimals, without its wrapper
        samples: npt.NDArray[np.float64] = self._q * np.rint(y / self._q)
        return samples

    def frame(self, truth: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        if self.spec is None:
            return np.asarray(truth[-1], dtype=float).copy()
        y = self.raw(truth)
        if self._sos is None:
            last: npt.NDArray[np.float64] = y[-1]
            return last
        if self._zi is None:  # start at rest on the first sample, not from zero (no start-up transient)
            self._zi = signal.sosfilt_zi(self._sos)[:, None] * y[0][None, :, None]  # (sections, axes, 2)
        # The public function runs the kernel the lab called directly before
        # (scipy.signal._sosfilt._sosfilt) on the same (axes, samples) copy and state, so the numbers
        # are that kernel's; its checks and axis moves cost ~15x the filtering of one period's 10
        # samples, ~60 us a call: lab_grade frames take ~1.3x as long as with the kernel called
        # directly, the price of not depending on scipy's internals (docs/benchmarks.md).
        x, self._zi = signal.sosfilt(self._sos, y.T, axis=-1, zi=self._zi)
        filtered: npt.NDArray[np.float64] = x[:, -1]
        return filtered

    def output_noise_std(self) -> npt.NDArray[np.float64]:
        """Std of the 100 Hz reading's white-noise part: sigma * sqrt(sum h^2) over the filter's
        impulse response h (sigma itself without a filter); quantisation excluded."""
        if self.spec is None:
            return np.zeros(6)
        if self._sos is None:
            return self._sigma.copy()
        impulse = np.zeros(4096)
        impulse[0] = 1.0
        h = signal.sosfilt(self._sos, impulse)
        return self._sigma * float(np.sqrt(np.sum(h**2)))
