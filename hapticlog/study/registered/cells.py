"""The pre-registered study's named configurations. `primary` is registration 2's primary cell
(docs/preregistration2.md: the paper's one-layer motion decoder, fresh replicate seeds); `template`
is registration 1's primary cell (docs/preregistration.md, now a sensitivity cell), with its
sensitivity variants (linear architecture, equal step-1 optimiser steps) and the 12 cells of its
sensitivity grid. `hapticlog experiment --config NAME` runs one of them; `--config previous` is
the earlier one-simulator study (hapticlog.study.previous.pipeline).

Every number here is a registration's, as amended before any run (Amendment 1 in
docs/preregistration.md: hidden width 32, the paper's 10000 step-2 epochs); none is tuned to a result.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from hapticlog.errors import HapticlogError
from hapticlog.study.config import SPLITS

# Models with a motion decoder, in the order the report lists them (docs/preregistration.md, sec. 3).
PRETRAINED = "pretrained"  # + _M: pretrained_10 ... pretrained_1000
FROZEN_CONTROLS = ("random_encoder", "pca5", "oracle")
JOINT_MODELS = ("baseline", "baseline_pool_norm")
NO_DECODER = ("mean_demo", "demonstration")

POOL_SEED = 20261213  # the 5000-exploration sim pool, recorded once
BOOTSTRAP_SEED = 20261213
REGISTRATION1_SEEDS = 20261213  # replicate seeds of registration 1's cells
REGISTRATION2_SEEDS = 20261221  # registration 2's fresh replicates (docs/preregistration2.md)
SENSORS = ("none", "lab_grade", "low_cost")


@dataclasses.dataclass(frozen=True)
class Cell:
    name: str
    sensor: str = "lab_grade"
    contact_variability: bool = True
    demonstrator_variability: bool = True
    architecture: str = "template"
    hidden_dim: int = 32
    replicates: int = 20
    m_values: tuple[int, ...] = (10, 30, 100, 300, 1000)
    pool_size: int = 5000
    probe_explorations: int = 200
    pretrain_epochs: int = 200
    pretrain_batch_size: int = 32
    # None: the paper's epochs whatever M (primary); an int: that many optimiser steps for every M
    equal_steps: int | None = None
    lfd_epochs: int = 10000  # the paper's (Amendment 1 keeps it)
    wipe_start: int = 300  # endpoints over wipe frames wipe_start..1999
    splits: tuple[str, ...] = tuple(SPLITS)  # the paper's four; fewer only for the smoke test
    # replicate r's seeds come from SeedSequence([seed_base, 0x5EED, r]) (replicate.replicate_seeds)
    seed_base: int = REGISTRATION1_SEEDS
    # the analysis rule: 1 (registration 1: failures imputed at the split's worst value) or 2
    # (registration 2: failures their own endpoint, complete pairs in interpretable splits)
    registration: int = 1

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise HapticlogError(f"sensor {self.sensor!r}: use one of {', '.join(SENSORS)}")
        if max(self.m_values) > self.pool_size:
            raise HapticlogError(f"M={max(self.m_values)} needs a pool of at least that many explorations")
        unknown = [s for s in self.splits if s not in SPLITS]
        if unknown or not self.splits:
            raise HapticlogError(f"unknown split {unknown[0] if unknown else ''!r}; splits are {', '.join(SPLITS)}")
        if self.replicates < 1:
            raise HapticlogError("a cell needs at least one replicate")

    @property
    def m_max(self) -> int:
        return max(self.m_values)

    def pretrain_epochs_for(self, m: int) -> int:
        """Step-1 epochs for a set of M explorations: the paper's 200, or as many as give
        `equal_steps` optimiser steps (batches of pretrain_batch_size)."""
        if self.equal_steps is None:
            return self.pretrain_epochs
        return max(1, math.ceil(self.equal_steps / math.ceil(m / self.pretrain_batch_size)))

    def models(self) -> list[str]:
        """Every model and control of one split, in report order."""
        return [
            *(f"{PRETRAINED}_{m}" for m in self.m_values),
            *JOINT_MODELS,
            *FROZEN_CONTROLS,
            *NO_DECODER,
        ]

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


TEMPLATE = Cell("template")  # registration 1's primary cell
PRIMARY = Cell("primary", architecture="literal", seed_base=REGISTRATION2_SEEDS, registration=2)


def _grid() -> dict[str, Cell]:
    """Registration 1's 12 sensitivity cells; the one with the template cell's settings is that cell
    itself (named `template`), so `--config grid --out DIR` reuses DIR/template instead of computing
    it again."""
    out: dict[str, Cell] = {}
    for sensor in SENSORS:
        for contact in (False, True):
            for demo in (False, True):
                name = f"grid-{sensor}-contact_{'on' if contact else 'off'}-demo_{'on' if demo else 'off'}"
                cell = Cell(name, sensor=sensor, contact_variability=contact, demonstrator_variability=demo)
                if dataclasses.replace(cell, name=TEMPLATE.name) == TEMPLATE:
                    cell = TEMPLATE
                out[cell.name] = cell
    return out


GRID = _grid()
CELLS: dict[str, Cell] = {
    "primary": PRIMARY,
    "template": TEMPLATE,
    "linear": dataclasses.replace(TEMPLATE, name="linear", architecture="linear"),
    "equal_steps": dataclasses.replace(TEMPLATE, name="equal_steps", equal_steps=6400),
    **{name: cell for name, cell in GRID.items() if name != TEMPLATE.name},
    # every stage on a small scale, one split (tests, trying the command out): the primary design
    "smoke": dataclasses.replace(
        PRIMARY,
        name="smoke",
        replicates=2,
        m_values=(10, 40),
        pool_size=60,
        probe_explorations=10,
        pretrain_epochs=5,
        lfd_epochs=30,
        hidden_dim=8,
        splits=("friction_interpolation",),
    ),
}
# `hapticlog demo` (the README's main job): the primary design on one split, one replicate, M = 200
CELLS["demo"] = dataclasses.replace(
    PRIMARY,
    name="demo",
    replicates=1,
    m_values=(200,),
    pool_size=200,
    probe_explorations=20,
    splits=("friction_extrapolation",),
)
GRID_CELLS = tuple(GRID)  # the template cell among them


def get_cell(name: str) -> Cell:
    if name not in CELLS:
        raise HapticlogError(
            f"unknown configuration {name!r}; use previous, grid (all grid cells), or one of {', '.join(CELLS)}"
        )
    return CELLS[name]
