"""Sponge properties: the paper's random ranges, the named 4 x 3 demonstration grid, parsing.

A sponge is three PyBullet contact parameters on the sponge link: contact stiffness (N/m),
lateral friction and spinning friction coefficients. The labels travel with the data (the
`label.sponge` feature, hapticlog.dataset.labels, and `meta/sponges.jsonl`) for evaluation only;
no LeRobot policy takes `label.*` as an input (older datasets and lerobot-record recordings carry
`observation.sponge`, which LeRobot would hand a policy as one).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

from hapticlog.errors import HapticlogError

# The sponge labels as scalar features (what the LeRobot robot reports with each observation).
SPONGE_NAMES = ("stiffness", "lateral_friction", "spinning_friction")

# The paper's ranges (Sec. IV-C-1).
STIFFNESS_RANGE = (80.0, 1000.0)
LATERAL_FRICTION_RANGE = (0.2, 8.0)
SPINNING_FRICTION_RANGE = (0.0, 4.0)

# Grid levels, softest and smoothest first. Stiffness is log-spaced over most of the range (a
# human feels stiffness as a ratio, and the contact force at a given press depth scales with k);
# friction levels are log-spaced too, with the spinning coefficient a fixed fraction of the lateral
# one, as for a real sponge surface whose roughness drives both.
STIFFNESS_LEVELS = (100.0, 200.0, 400.0, 800.0)
LATERAL_FRICTION_LEVELS = (0.4, 1.2, 3.6)
SPINNING_PER_LATERAL = 0.25

# Each grid name's values: a name from this table belongs to those values only (Sponge refuses a
# custom sponge under a grid name, which training, merging and replaying would take for the grid's).
GRID_VALUES: dict[str, tuple[float, float, float]] = {
    f"k{ki}-f{fi}": (k, mu, mu * SPINNING_PER_LATERAL)
    for ki, k in enumerate(STIFFNESS_LEVELS, start=1)
    for fi, mu in enumerate(LATERAL_FRICTION_LEVELS, start=1)
}


@dataclasses.dataclass(frozen=True)
class Sponge:
    stiffness: float
    lateral_friction: float
    spinning_friction: float
    name: str | None = None

    def __post_init__(self) -> None:
        check_sponge_values(self.stiffness, self.lateral_friction, self.spinning_friction)
        grid = GRID_VALUES.get(self.name) if self.name is not None else None
        if grid is not None and self.values != grid:
            k, mu, spin = grid
            raise ValueError(
                f"sponge name {self.name!r} belongs to the grid sponge k={k:g}:mu={mu:g}:spin={spin:g}, not to "
                f"k={self.stiffness:g}:mu={self.lateral_friction:g}:spin={self.spinning_friction:g}; "
                "give a custom sponge a name that is not a grid name"
            )

    @property
    def values(self) -> tuple[float, float, float]:
        """What makes a sponge the sponge it is: two with equal values are one sponge, named or not."""
        return (float(self.stiffness), float(self.lateral_friction), float(self.spinning_friction))

    def to_json(self) -> dict[str, float | str]:
        out: dict[str, float | str] = {
            "stiffness": float(self.stiffness),
            "lateral_friction": float(self.lateral_friction),
            "spinning_friction": float(self.spinning_friction),
        }
        if self.name is not None:
            out["name"] = self.name
        return out

    @classmethod
    def from_json(cls, d: object) -> Sponge:
        """A sponge from its `meta/sponges.jsonl` record; a ValueError naming the field for a
        missing, non-numeric, non-finite or out-of-range value (labels are read from files that
        may have been edited)."""
        if not isinstance(d, dict):
            raise ValueError(f"expected a JSON object, got {d!r}")
        values = []
        for key in ("stiffness", "lateral_friction", "spinning_friction"):
            value = d.get(key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"sponge {key} is {value!r}, not a number")
            values.append(float(value))
        name = d.get("name")
        if name is not None and not isinstance(name, str):
            raise ValueError(f"sponge name is {name!r}, not a string")
        stiffness, lateral, spinning = values
        return cls(stiffness, lateral, spinning, name=name)

    @property
    def levels(self) -> tuple[int, int] | None:
        """(stiffness level, friction level), 1-based, for a grid sponge; None otherwise."""
        if self.name is None or self.name not in GRID:
            return None
        k, f = self.name.split("-")
        return int(k[1:]), int(f[1:])


def check_sponge_values(stiffness: float, lateral_friction: float, spinning_friction: float) -> None:
    """Refuse non-finite or out-of-range values with one message naming the offender."""
    for label, value, (lo, hi) in (
        ("stiffness", stiffness, STIFFNESS_RANGE),
        ("lateral_friction", lateral_friction, LATERAL_FRICTION_RANGE),
        ("spinning_friction", spinning_friction, SPINNING_FRICTION_RANGE),
    ):
        if not math.isfinite(value):
            raise ValueError(f"sponge {label}={value} is not a finite number")
        if not lo <= value <= hi:
            raise ValueError(f"sponge {label}={value} is outside the supported range [{lo}, {hi}]")


GRID: dict[str, Sponge] = {name: Sponge(*values, name=name) for name, values in GRID_VALUES.items()}


def random_sponge(seed: int, index: int) -> Sponge:
    """The exploration sponge for episode `index` of a run seeded with `seed`.

    Depends only on (seed, index), so a resumed or parallel run draws the same sponges as an
    unbroken serial one. Stiffness and lateral friction are log-uniform: each spans more than an
    order of magnitude, and uniform draws would put almost all sponges at the stiff, rough end
    (80% of a uniform k draw is above 264 N/m). Spinning friction starts at 0, so it is uniform.
    """
    rng = np.random.default_rng([seed, index])
    log_k = rng.uniform(math.log(STIFFNESS_RANGE[0]), math.log(STIFFNESS_RANGE[1]))
    log_mu = rng.uniform(math.log(LATERAL_FRICTION_RANGE[0]), math.log(LATERAL_FRICTION_RANGE[1]))
    spin = rng.uniform(*SPINNING_FRICTION_RANGE)
    return Sponge(
        stiffness=float(min(max(math.exp(log_k), STIFFNESS_RANGE[0]), STIFFNESS_RANGE[1])),
        lateral_friction=float(min(max(math.exp(log_mu), LATERAL_FRICTION_RANGE[0]), LATERAL_FRICTION_RANGE[1])),
        spinning_friction=float(spin),
    )


def parse_sponges(spec: str, *, many: bool = True) -> list[Sponge]:
    """`all`, or a comma-separated list of grid names (`k1-f1,k4-f3`) and custom sponges written
    `k=300:mu=1.5:spin=0.4` (spin optional, default a quarter of mu). A bad spec is a
    HapticlogError naming the offending item. A sponge listed twice (the same values, under any
    name or none, or the same name) is refused: it would count one demonstration twice or record it twice.
    `many=False` (an option naming one sponge) does not take or suggest `all`."""
    try:
        sponges = _parse_sponges(spec, many)
    except ValueError as err:
        raise HapticlogError(str(err)) from None
    seen: set[tuple[float, float, float] | str | None] = set()
    for sponge in sponges:
        keys = {sponge.values, sponge.name} - {None}  # a name names one sponge, values are one sponge
        if keys & seen:
            raise HapticlogError(
                f"sponge {names([sponge])[0]!r} is listed twice in {spec.strip()!r}; name each sponge once"
            )
        seen |= keys
    return sponges


def parse_one_sponge(spec: str, option: str = "--sponge") -> Sponge:
    sponges = parse_sponges(spec, many=False)
    if len(sponges) != 1:
        raise HapticlogError(f"{option} must name exactly one sponge, got {len(sponges)} from {spec!r}")
    return sponges[0]


def _parse_sponges(spec: str, many: bool) -> list[Sponge]:
    spec = spec.strip()
    if spec == "all" and many:
        return list(GRID.values())
    out: list[Sponge] = []
    for item in filter(None, (s.strip() for s in spec.split(","))):
        if item in GRID:
            out.append(GRID[item])
        elif "=" in item:
            out.append(_parse_custom(item))
        else:
            every = "'all', " if many else ""  # an option naming one sponge cannot take 'all'
            raise ValueError(
                f"unknown sponge {item!r}: use a grid name ({', '.join(GRID)}), {every}"
                "or custom values like k=300:mu=1.5:spin=0.4"
            )
    if not out:
        raise ValueError("no sponge named")
    return out


def _parse_custom(item: str) -> Sponge:
    fields = {}
    for part in item.split(":"):
        key, _, value = part.partition("=")
        key = key.strip()
        if key not in ("k", "mu", "spin", "name"):
            raise ValueError(f"custom sponge {item!r}: unknown field {key!r} (use k, mu, spin, name)")
        fields[key] = value.strip()
    if "k" not in fields or "mu" not in fields:
        raise ValueError(f"custom sponge {item!r}: needs at least k=... and mu=...")
    try:
        k, mu = float(fields["k"]), float(fields["mu"])
        spin = float(fields["spin"]) if "spin" in fields else mu * SPINNING_PER_LATERAL
    except ValueError as err:
        raise ValueError(f"custom sponge {item!r}: {err}") from None
    return Sponge(k, mu, spin, name=fields.get("name"))


def names(sponges: Iterable[Sponge]) -> list[str]:
    return [s.name or f"k={s.stiffness:g}:mu={s.lateral_friction:g}" for s in sponges]
