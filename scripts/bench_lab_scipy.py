"""What the lab scene's move from scipy's private filter kernels to its public functions costs (issue 25,
item 8): the private calls it made before (`scipy.signal._sosfilt._sosfilt` in the F/T sensor,
`scipy.signal._sigtools._linear_filter` in the sponge's contact) beside the public `signal.sosfilt` /
`signal.lfilter` that replaced them, side by side in this one process.

    .venv/bin/python scripts/bench_lab_scipy.py [ROUNDS] [--calls=N] [--sensors=lab_grade,none,low_cost]

1. Per call, on the shapes and the filters the lab uses every 100 Hz control frame: the sensor's
   4th-order Butterworth (lab_grade: 2 sections) on one period of 10 samples x 6 axes with the
   carried state, and the standard-linear-solid recursion on 10 samples x 20 contact points. Each
   pair runs interleaved (3 x best of 7 repeats of N calls) and must give identical numbers, state
   included, period after period.
2. Where it matters, a whole lab episode: explore + the 2000-frame playback of the demonstrated
   motion (scripts/bench_lab.py's measurement, ROUNDS interleaved rounds after a warm-up), the lab
   scene as of PRIVATE (the private calls; read from git) beside the current one, per sensor level.
   The sosfilt call runs only where the sensor filters (lab_grade); the lfilter call on every level.

Prints CPU times (process_time), the ratios public / private, and the max |reading difference| of
each comparison (0: the public functions run the same kernels on the same arrays).
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.signal._sigtools import _linear_filter  # the private kernels, timed here only
from scipy.signal._sosfilt import _sosfilt

from hapticlog.robots.lab.material import ContactModel, LabSponge
from hapticlog.robots.lab.sensor import LAB_GRADE, SAMPLE_HZ
from hapticlog.sponges import GRID

PRIVATE = "304bfbc"  # the lab scene calling the private kernels (its modules as at the commit before the change)
ROOT = Path(__file__).resolve().parents[1]


def _bench_lab():
    spec = importlib.util.spec_from_file_location("bench_lab", ROOT / "scripts" / "bench_lab.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def best_us(fn, calls: int, repeats: int = 7) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, time.process_time() - t)
    return 1e6 * best / calls


def per_call(calls: int) -> list[tuple[str, float, float]]:
    """(name, private us, public us) per call, each side called as the lab calls it, state carried."""
    rng = np.random.default_rng(0)
    # the sensor, FTSensor.frame: one period (10 samples x 6 axes) through the lab_grade Butterworth
    sos = signal.butter(LAB_GRADE.filter_order, LAB_GRADE.cutoff_hz, fs=LAB_GRADE.rate_hz, output="sos")
    periods = rng.normal(size=(8, SAMPLE_HZ // 100, 6))
    y = periods[0]
    rest = signal.sosfilt_zi(sos)
    state = {
        "private": rest[None] * y[0][:, None, None],  # the former layout (axes, sections, 2), in place
        "public": rest[:, None] * y[0][None, :, None],  # sosfilt's zi layout (sections, axes, 2)
    }

    def sos_private(y=y):
        x = np.ascontiguousarray(y.T)
        _sosfilt(sos, x, state["private"])
        return x[:, -1]

    def sos_public(y=y):
        x, state["public"] = signal.sosfilt(sos, y.T, axis=-1, zi=state["public"])
        return x[:, -1]

    for period in periods:  # the same readings and the same carried state, period after period
        assert np.array_equal(sos_private(period), sos_public(period)), "sosfilt differs"
        assert np.array_equal(state["private"], np.moveaxis(state["public"], 0, 1)), "sosfilt state differs"

    # the contact, ContactModel.normal_forces: h_i = a h_(i-1) + b dE_i on 10 samples x 20 points
    model = ContactModel(LabSponge.from_sponge(GRID["k2-f2"]), n_points=20, dt=1.0 / SAMPLE_HZ)
    b, a = model._h_num, model._h_den
    de = rng.normal(size=(SAMPLE_HZ // 100, 20))
    h = rng.normal(size=20)

    def lf_private():
        return _linear_filter(b, a, de, 0, model._a * h[None])[0]

    def lf_public():
        return signal.lfilter(b, a, de, axis=0, zi=model._a * h[None])[0]

    assert np.array_equal(lf_private(), lf_public()), "lfilter differs"
    rows = []
    for name, private, public in (
        ("sensor: sosfilt, 2 sections, (6, 10)", sos_private, sos_public),
        ("contact: lfilter, order 1, (10, 20)", lf_private, lf_public),
    ):
        p = q = float("inf")
        for _ in range(3):  # interleaved, so a busy neighbour slows both alike
            p, q = min(p, best_us(private, calls)), min(q, best_us(public, calls))
        rows.append((name, p, q))
    return rows


def main(argv: list[str]) -> None:
    args = [a for a in argv if not a.startswith("--")]
    rounds = int(args[0]) if args else 5
    calls = int(next((a.split("=", 1)[1] for a in argv if a.startswith("--calls=")), "2000"))
    sensors = next((a.split("=", 1)[1] for a in argv if a.startswith("--sensors=")), "lab_grade,none,low_cost")
    print(f"scipy {__import__('scipy').__version__}, numpy {np.__version__}")
    print(f"1. per call (CPU, best of 7 x {calls} calls, interleaved)")
    extra = {}
    for name, p, q in per_call(calls):
        extra[name.split(":")[0]] = q - p
        print(f"  {name:40s} private {p:7.2f} us  public {q:7.2f} us  public / private {q / p:5.2f}  (+{q - p:.1f} us)")
    print(
        f"  per 100 Hz frame: +{extra['contact']:.0f} us on every sensor level, "
        f"+{extra['sensor'] + extra['contact']:.0f} us with lab_grade (the only level that filters)"
    )
    bench_lab = _bench_lab()
    bench_lab.reference_modules(PRIVATE)
    print(f"2. a whole lab episode (explore + 2000-frame playback, k2-f2, {rounds} rounds): private = {PRIVATE}")
    for sensor in sensors.split(","):
        r = bench_lab.compare(sensor, rounds)
        cpu, frames, step = r["cpu"], r["frames"], r["step"]
        per_frame = {k: 1e3 * cpu[k] / frames[k] for k in cpu}
        print(
            f"  {sensor:9s}: frame private {per_frame['reference']:.3f} ms  public {per_frame['current']:.3f} ms  "
            f"public / private {per_frame['current'] / per_frame['reference']:.3f};  scene step private "
            f"{1e3 * step['reference']:.3f} ms  public {1e3 * step['current']:.3f} ms  "
            f"public / private {step['current'] / step['reference']:.3f};  episode private "
            f"{cpu['reference'] / rounds:.3f} s  public {cpu['current'] / rounds:.3f} s;  "
            f"max |reading difference| {r['err']:.3g}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
