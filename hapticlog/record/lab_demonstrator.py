"""The lab demonstrator: hapticlog.record.demonstrator's model with the paper's force magnitudes.

Same machinery (SimulatedDemonstrator), different parameters, chosen from the paper and fixed in
advance (docs/lab.md):

* forces of the paper's order: F_max = 40 N at the reference stiffness and a drag of up to 30 N the
  demonstrator pushes against (the paper's human pressed "as much force as possible"; its force
  RMSEs reach 25 N and the largest demo-vs-generated difference is 48 N, sim's F_max was 10 N);
* presses at most 30 mm (75 % of the 40 mm sponge; the foam model is not valid into densification);
* trial-to-trial variation: F* scaled per demonstration by exp(0.15 z), z ~ N(0, 1) clipped at 2;
* a path speed that depends on friction: angular speed x (1 / mu_hat) ** 0.2 (slower on a rougher
  sponge: x1.20 at mu 0.4, x0.77 at mu 3.6);
* the sim demonstrator's x/y tremor and slow speed/radius jitter are kept as they are.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from hapticlog.record.demonstrator import DemonstratorConfig

LAB_DEMONSTRATOR = {
    "f_max": 40.0,
    "f_drag": 30.0,
    "max_depth": 0.030,
    "force_jitter": 0.15,
    "speed_friction_exponent": 0.2,
    "speed_mu_ref": 1.0,
}


def lab_demonstrator_options(**overrides: Any) -> dict[str, Any]:
    """The lab parameters as DemonstratorConfig fields (e.g. for `record_demos(demonstrator=...)`)."""
    out = {**LAB_DEMONSTRATOR, **overrides}
    DemonstratorConfig(**out)  # refuse unknown fields now
    return out


def lab_demonstrator_config(**overrides: Any) -> DemonstratorConfig:
    return dataclasses.replace(DemonstratorConfig(), **lab_demonstrator_options(**overrides))
