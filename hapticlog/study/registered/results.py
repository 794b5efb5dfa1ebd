"""What the registered study's report reads of results.json's content, shared by its tables
(hapticlog.study.registered.report) and figures (hapticlog.study.registered.figures): the cell's models in
order, the registration whose rule decided, the endpoints' units and titles."""

from __future__ import annotations

from typing import Any

from hapticlog.study.registered.cells import Cell

Results = dict[str, Any]  # results.json's content (hapticlog.study.registered.runner.report_cell)

UNITS = {"force_rmse": "N", "z_rmse": "mm", "xyz_rmse": "mm"}
TITLES = {"force_rmse": "normal-force RMSE", "z_rmse": "z-motion RMSE", "xyz_rmse": "xyz-motion RMSE"}


def cell_models(results: Results) -> list[str]:
    """The models of the results' cell, in the cell's order, that the summary holds."""
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in results["cell"].items()}
    cell = Cell(**fields)
    return [m for m in cell.models() if m in results["summary"]]


def model_order(name: str) -> tuple[str, int]:
    """pretrained_10 < pretrained_30 < ... < pretrained_1000: by the number when a name ends in one."""
    stem, _, tail = name.rpartition("_")
    return (stem, int(tail)) if stem and tail.isdigit() else (name, 0)


def registration(results: Results) -> int:
    return int(results["cell"].get("registration", 1))
