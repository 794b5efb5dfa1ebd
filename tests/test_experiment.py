"""`hapticlog experiment` end to end on a tiny configuration: real data, training, playback, report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hapticlog.sponges import GRID
from hapticlog.study.config import SPLITS, ExperimentConfig, split_sponges
from hapticlog.study.previous.pipeline import run_experiment


def test_splits_are_the_papers_table_one():
    assert split_sponges("stiffness_interpolation") == (
        [n for n in GRID if n[1] in "14"],
        [n for n in GRID if n[1] in "23"],
    )
    assert split_sponges("stiffness_extrapolation")[1] == [n for n in GRID if n[1] in "14"]
    assert split_sponges("friction_interpolation") == (
        [n for n in GRID if n[-1] in "13"],
        [n for n in GRID if n[-1] == "2"],
    )
    assert split_sponges("friction_extrapolation")[1] == [n for n in GRID if n[-1] == "3"]
    for split in SPLITS:
        train, test = split_sponges(split)
        assert not set(train) & set(test) and len(train) + len(test) == 12


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    cfg = ExperimentConfig(
        out=out,
        explore_episodes=12,
        m_values=(6, 12),
        seeds=(0, 1),
        splits=("friction_extrapolation",),
        # Step 2 at the paper's 10000 epochs: a decoder trained for a few hundred epochs has a
        # sample-to-sample ripple that the speed check refuses, so every playback would be refused
        # and only the refused branch would be tested.
        workers=2,
        probe_episodes=12,
        pretrain_epochs=3,
        lfd_epochs=None,
        rrd=out / "cmp.rrd",
        progress=False,
    )
    return cfg, run_experiment(cfg)


def test_results_cover_every_model_and_test_sponge(tiny):
    cfg, results = tiny
    on_disk = json.loads((cfg.out / "results/results.json").read_text())
    assert on_disk["config"]["m_values"] == [6, 12]
    cases = on_disk["per_case"]
    # (baseline + 2 M) x 2 seeds x 4 test sponges of the friction-extrapolation split
    assert len(cases) == 3 * 2 * 4
    assert {c["sponge"] for c in cases} == set(split_sponges("friction_extrapolation")[1])
    for c in cases:
        assert np.isfinite(c["motion_rmse_mm"]) and c["motion_rmse_mm"] > 0
        if not c["refused"]:
            assert np.isfinite(c["normal_force_rmse_n"])
    # the force-error path is exercised, not only the refused branch
    played = [c for c in cases if c["completed"]]
    assert len(played) >= len(cases) // 2, [c["refused"] for c in cases]
    assert all(np.isfinite(c["normal_force_rmse_n"]) and c["normal_force_rmse_n"] > 0 for c in played)
    assert all(np.isfinite(c["force_rmse_n"]) and c["peak_normal_force_n"] > 0 for c in played)
    table = results["splits"]["friction_extrapolation"]
    assert set(table) == {"baseline", "pretrained_M6", "pretrained_M12", "significance"}
    assert table["baseline"]["motion_rmse_mm"]["n"] == 2
    assert set(results["latent"]["tsne"]) == {
        "baseline",
        "pretrained_M6",
        "pretrained_M12",
        "pressing_only",
        "lateral_only",
    }
    assert all(len(xy) == 12 for xy in results["latent"]["tsne"].values())
    assert set(results["timing_s"]) >= {"data", "pretrain", "lfd", "playback", "total"}


def test_figures_tables_and_rerun_recording_are_written(tiny):
    cfg, _ = tiny
    out = cfg.out / "results"
    for name in (
        "motion_rmse.png",
        "force_rmse.png",
        "tsne_latent.png",
        "tsne_exploratory_actions.png",
        "force_profile.png",
    ):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    md = (out / "results.md").read_text()
    assert "| pretrained_M12 |" in md and "paper, pre-trained M=1000" in md
    # failed playbacks are counted where the force averages leave them out
    table = json.loads((out / "results.json").read_text())["splits"][cfg.splits[0]]
    for variant in ("baseline", "pretrained_M12"):
        e = table[variant]
        assert e["playbacks"] == 2 * 4
        row = f"| {variant} | {e['refused_playbacks']} refused, {e['force_stopped_playbacks']} stopped of 8 |"
        assert row in md.split("## Playbacks refused")[1], row
    from rerun.experimental import RrdReader

    paths = {str(chunk.entity_path) for chunk in RrdReader(cfg.rrd).store().stream()}
    assert "/demonstration_playback/wrench/fz" in paths
    results = json.loads((out / "results.json").read_text())
    sponge = split_sponges(cfg.splits[0])[1][0]
    for method, m in (("pretrained", max(cfg.m_values)), ("baseline", None)):
        case = next(
            c
            for c in results["per_case"]
            if c["method"] == method and c["M"] == m and c["seed"] == 0 and c["sponge"] == sponge
        )
        expected = f"/{method}/refused" if case["refused"] else f"/{method}/wrench/fz/generated"
        assert expected in paths, (method, case["refused"])


def test_user_exploration_dataset_is_never_extended(tiny, tmp_path):
    from hapticlog.errors import HapticlogError

    cfg, _ = tiny
    with pytest.raises(HapticlogError, match="fewer than the 20 needed"):
        run_experiment(
            ExperimentConfig(
                out=tmp_path,
                explore_root=cfg.out / "data/explore",
                explore_episodes=20,
                m_values=(20,),
                seeds=(0,),
                progress=False,
            )
        )
