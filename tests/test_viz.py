"""hapticlog.viz and `hapticlog view`: real .rrd files, read back with Rerun's own reader.

Rerun 0.33 has no `rerun.dataframe` module; its dataframe queries go through a catalog server and
need `datafusion`, which is not installed here. The reader used is `rerun.experimental.RrdReader`
(the replacement 0.32+ names for the deprecated `rerun.recording.load_recording`): it yields the
stored chunks as Arrow record batches, so every check below is on what is actually in the file.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from hapticlog.episode import (
    DEMO_FRAMES,
    EXPLORATION_FRAMES,
    FPS,
    LATERAL_FRAMES,
    PRESS_FRAMES,
    WRENCH_NAMES,
    Episode,
    exploration_phases,
)
from hapticlog.errors import HapticlogError
from hapticlog.sponges import GRID, Sponge
from hapticlog.viz.blueprints import comparison_blueprint, default_blueprint
from hapticlog.viz.comparison import log_comparison
from hapticlog.viz.episode_log import TABLE_MARGIN, log_episode, phase_runs, table_box
from hapticlog.viz.stream import FRAME_INDEX_TIMELINE, TIMESTAMP_TIMELINE, finish, make_recording
from hapticlog.workspace import DEFAULT_TABLE_HEIGHT, TABLE_CENTRE_XY, TABLE_HALF_EXTENTS

_SKIP = {"rerun.controls.RowId"}
# What lerobot-dataset-viz logs (lerobot/scripts/lerobot_dataset_viz.py: `rr.set_time("frame_index",
# sequence=...)`, `rr.set_time("timestamp", timestamp=...)`), as Arrow index columns in the file.
LEROBOT_TIMELINES = {"frame_index": "int64", "timestamp": "timestamp[ns]"}


def without_log_timelines(timelines: set[tuple[str, str]]) -> dict[str, str]:
    """The timelines of rows logged with `rr.log`, less the two rerun adds to each (log_time, log_tick)."""
    out = dict(timelines)
    assert (out.pop("log_time"), out.pop("log_tick")) == ("timestamp[ns]", "int64")
    return out


def index_columns(rb) -> dict[str, str]:
    """{timeline name: Arrow type} of a chunk's index (timeline) columns."""
    return {f.name: str(f.type) for f in rb.schema if (f.metadata or {}).get(b"rerun:kind") == b"index"}


class Rrd:
    """Everything in one .rrd recording store, keyed by (entity path, component)."""

    def __init__(self, path: Path) -> None:
        from rerun.experimental import RrdReader

        reader = RrdReader(path)
        self.num_blueprints = len(reader.blueprints())
        self.static: dict[tuple[str, str], list] = {}
        self.timelines: dict[str, set[tuple[str, str]]] = defaultdict(set)  # entity -> (timeline, type)
        parts: dict[tuple[str, str], list] = defaultdict(list)
        for chunk in reader.store().stream():
            rb = chunk.to_record_batch()
            names = rb.schema.names
            entity = chunk.entity_path
            indexes = index_columns(rb)
            if not chunk.is_static:
                self.timelines[entity] |= set(indexes.items())
            for name in names:
                if name in _SKIP or name in indexes:
                    continue
                values = rb.column(name).to_pylist()
                if chunk.is_static:
                    self.static[(entity, name)] = values[-1]
                else:
                    frames = rb.column(FRAME_INDEX_TIMELINE).to_numpy()
                    times = rb.column(TIMESTAMP_TIMELINE).cast("int64").to_numpy()
                    parts[(entity, name)].append((frames, times, values))
        self.temporal: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, list]] = {}
        for key, chunks in parts.items():
            frames = np.concatenate([c[0] for c in chunks])
            times = np.concatenate([c[1] for c in chunks])
            values = [v for c in chunks for v in c[2]]
            order = np.argsort(frames, kind="stable")
            self.temporal[key] = (frames[order], times[order], [values[i] for i in order])

    @property
    def entities(self) -> set[str]:
        return {e for e, _ in self.static} | {e for e, _ in self.temporal}

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame_index, timestamp ns, one float per row) of a Scalars column."""
        frames, times, values = self.temporal[(entity, "Scalars:scalars")]
        assert all(len(v) == 1 for v in values), f"{entity}: expected one scalar per row"
        return frames, times, np.array([v[0] for v in values])

    def points(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        frames, _, values = self.temporal[(entity, "Points3D:positions")]
        assert all(len(v) == 1 for v in values), f"{entity}: expected one point per row"
        return frames, np.array([v[0] for v in values])

    def strips(self, entity: str) -> list[np.ndarray]:
        return [np.array(s) for s in self.static[(entity, "LineStrips3D:strips")]]


def write(tmp_path: Path, log, name: str = "out.rrd", **kwargs) -> Rrd:
    path = tmp_path / name
    rec = make_recording("hapticlog_test", path, **kwargs)
    log(rec)
    finish(rec)
    return Rrd(path)


def make_episode(n: int, seed: int = 0) -> Episode:
    """Each channel distinguishable (own offset), positions moving, phases as the recorder lays them."""
    rng = np.random.default_rng(seed)
    force = rng.normal(size=(n, 6)) + 10.0 * np.arange(1, 7)
    t = np.arange(n) / FPS
    state = np.stack([0.55 + 0.1 * np.sin(t), 0.08 * np.sin(2 * t), 0.2 + 0.01 * np.cos(t)], axis=1)
    action = state + rng.normal(scale=1e-3, size=(n, 3))
    if n == EXPLORATION_FRAMES:
        phase = exploration_phases()
    else:
        phase = np.repeat([0, 1, 2], [PRESS_FRAMES, LATERAL_FRAMES, n - EXPLORATION_FRAMES])
    return Episode(force, state, action, phase)


@pytest.fixture(scope="module")
def exploration() -> Episode:
    return make_episode(EXPLORATION_FRAMES, seed=1)


@pytest.fixture(scope="module")
def demo() -> Episode:
    return make_episode(DEMO_FRAMES, seed=2)


SPONGE = GRID["k2-f3"]


@pytest.fixture(scope="module")
def explo_rrd(tmp_path_factory, exploration) -> Rrd:
    return write(tmp_path_factory.mktemp("explo"), lambda rec: log_episode(rec, exploration, SPONGE))


@pytest.fixture(scope="module")
def demo_rrd(tmp_path_factory, demo) -> Rrd:
    return write(
        tmp_path_factory.mktemp("demo"),
        lambda rec: log_episode(rec, demo, SPONGE, prefix="demo/ep3", table_height=0.25),
    )


# -- per-frame data ----------------------------------------------------------------------------


def test_exploration_wrench_channels_have_400_rows_equal_to_the_force(explo_rrd, exploration):
    for i, ch in enumerate(WRENCH_NAMES):
        frames, _, values = explo_rrd.scalars(f"/episode/wrench/{ch}")
        assert len(values) == EXPLORATION_FRAMES
        np.testing.assert_array_equal(frames, np.arange(EXPLORATION_FRAMES))
        np.testing.assert_array_equal(values, exploration.force[:, i].astype(np.float64))


def test_demo_wrench_channels_have_2400_rows_equal_to_the_force(demo_rrd, demo):
    for i, ch in enumerate(WRENCH_NAMES):
        frames, _, values = demo_rrd.scalars(f"/demo/ep3/wrench/{ch}")
        assert len(values) == DEMO_FRAMES
        np.testing.assert_array_equal(frames, np.arange(DEMO_FRAMES))
        np.testing.assert_array_equal(values, demo.force[:, i].astype(np.float64))


def lerobot_timestamps_ns(frames: np.ndarray) -> np.ndarray:
    """The `timestamp` lerobot-dataset-viz gives frame k: the dataset's float32 timestamp k / FPS
    (`batch["timestamp"][i].item()`) as rerun stores float seconds, round(1e9 s) ns."""
    return np.round(1e9 * (frames / FPS).astype(np.float32).astype(np.float64)).astype(np.int64)


def test_every_column_is_on_lerobots_timelines_only(explo_rrd, demo_rrd):
    """frame_index (sequence) and timestamp (a timestamp, not a duration), as LeRobot's viewer logs
    them; hapticlog's former `frame` and `time` are gone, so one episode has one set of timelines."""
    for rrd in (explo_rrd, demo_rrd):
        temporal = {e for e, _ in rrd.temporal}
        assert len(temporal) >= 10
        for entity in temporal:
            assert dict(rrd.timelines[entity]) == LEROBOT_TIMELINES, entity


def test_frame_k_has_frame_index_k_and_timestamp_k_over_fps(demo_rrd):
    frames, times, _ = demo_rrd.scalars("/demo/ep3/wrench/fz")
    np.testing.assert_array_equal(frames, np.arange(DEMO_FRAMES))
    # k / 100 s, to the float32 rounding of the dataset's timestamp column (under 1 us here) ...
    assert np.abs(times - frames * (1_000_000_000 // FPS)).max() < 1_000
    assert times[100] == 1_000_000_000 and times[-1] == 23_989_999_771  # 1 s; float32(23.99) s
    # ... exactly the nanoseconds LeRobot's viewer gives the same frame (compared with its own file
    # in test_timelines_match_lerobot_dataset_viz_frame_for_frame)
    np.testing.assert_array_equal(times, lerobot_timestamps_ns(frames))


def test_demo_logs_the_normal_force_against_time(demo_rrd, demo):
    frames, times, values = demo_rrd.scalars("/demo/ep3/normal_force")
    assert len(values) == DEMO_FRAMES
    np.testing.assert_array_equal(values, demo.force[:, WRENCH_NAMES.index("fz")].astype(np.float64))
    np.testing.assert_array_equal(times, lerobot_timestamps_ns(frames))


def test_measured_and_commanded_positions_per_frame(demo_rrd, demo):
    frames, pts = demo_rrd.points("/demo/ep3/ee")
    np.testing.assert_array_equal(frames, np.arange(DEMO_FRAMES))
    np.testing.assert_array_equal(pts, demo.state)
    frames, pts = demo_rrd.points("/demo/ep3/commanded")
    assert len(frames) == DEMO_FRAMES
    np.testing.assert_array_equal(pts, demo.action)


def test_static_3d_paths_hold_the_whole_measured_and_commanded_path(explo_rrd, exploration):
    (path,) = explo_rrd.strips("/episode/ee_path")
    np.testing.assert_array_equal(path, exploration.state)
    (cmd,) = explo_rrd.strips("/episode/commanded_path")
    np.testing.assert_array_equal(cmd, exploration.action)
    assert ("/episode/ee_path", "LineStrips3D:strips") not in explo_rrd.temporal


def test_scene_is_z_up(explo_rrd):
    import rerun as rr

    got = explo_rrd.static[("/episode", "ViewCoordinates:xyz")]
    assert got == [[int(c) for c in rr.ViewCoordinates.RIGHT_HAND_Z_UP.coordinates]]


# -- phases ------------------------------------------------------------------------------------


def test_phase_scalar_column_equals_the_phase_and_draws_as_steps(demo_rrd, demo):
    frames, _, values = demo_rrd.scalars("/demo/ep3/phase")
    np.testing.assert_array_equal(frames, np.arange(DEMO_FRAMES))
    np.testing.assert_array_equal(values, demo.phase.astype(np.float64))
    style = demo_rrd.static[("/demo/ep3/phase", "SeriesLines:interpolation_mode")]
    assert style != [] and style[0] != 1  # not Linear (= 1)


def test_phase_state_changes_at_each_phase_start(demo_rrd):
    frames, _, states = demo_rrd.temporal[("/demo/ep3/phase_state", "StateChange:state")]
    np.testing.assert_array_equal(frames, [0, PRESS_FRAMES, EXPLORATION_FRAMES])
    assert [s[0] for s in states] == ["press", "lateral", "wipe"]


def test_phase_boundary_markers_sit_on_the_fz_curve(demo_rrd, explo_rrd, demo, exploration):
    fz = WRENCH_NAMES.index("fz")
    frames, _, values = demo_rrd.scalars("/demo/ep3/phase_boundaries")
    np.testing.assert_array_equal(frames, [PRESS_FRAMES, EXPLORATION_FRAMES])
    np.testing.assert_array_equal(values, demo.force[frames, fz].astype(np.float64))
    assert ("/demo/ep3/phase_boundaries", "SeriesPoints:markers") in demo_rrd.static
    frames, _, values = explo_rrd.scalars("/episode/phase_boundaries")
    np.testing.assert_array_equal(frames, [PRESS_FRAMES])
    np.testing.assert_array_equal(values, exploration.force[[PRESS_FRAMES], fz].astype(np.float64))


def test_phases_document_lists_each_run_with_frames_and_seconds(demo_rrd):
    text = demo_rrd.static[("/demo/ep3/phases", "TextDocument:text")][0]
    assert "| press | 0–199 | 0.00–2.00 |" in text
    assert "| lateral | 200–399 | 2.00–4.00 |" in text
    assert "| wipe | 400–2399 | 4.00–24.00 |" in text


def test_phase_runs():
    assert phase_runs(np.array([0, 0, 1, 1, 1, 2])) == [(0, 0, 2), (1, 2, 5), (2, 5, 6)]
    assert phase_runs(np.array([2])) == [(2, 0, 1)]


# -- styling and static context ----------------------------------------------------------------


def test_wrench_series_are_named_with_units_and_coloured_once_statically(explo_rrd):
    colors = set()
    for ch in WRENCH_NAMES:
        entity = f"/episode/wrench/{ch}"
        unit = "N" if ch.startswith("f") else "N·m"
        assert explo_rrd.static[(entity, "SeriesLines:names")] == [f"{ch} [{unit}]"]
        assert (entity, "SeriesLines:names") not in explo_rrd.temporal
        colors.add(explo_rrd.static[(entity, "SeriesLines:colors")][0])
    assert len(colors) == 6


def test_sponge_properties_are_logged_as_values_and_text(explo_rrd):
    s = explo_rrd.static
    assert s[("/episode/sponge", "stiffness")] == [SPONGE.stiffness]
    assert s[("/episode/sponge", "lateral_friction")] == [SPONGE.lateral_friction]
    assert s[("/episode/sponge", "spinning_friction")] == [SPONGE.spinning_friction]
    assert s[("/episode/sponge", "name")] == ["k2-f3"]
    text = s[("/episode/sponge", "TextDocument:text")][0]
    assert "k2-f3" in text and f"{SPONGE.stiffness:g} N/m" in text


def test_no_sponge_entity_without_a_sponge_and_unnamed_sponge_is_fine(tmp_path, exploration):
    rrd = write(tmp_path, lambda rec: log_episode(rec, exploration, None), name="a.rrd")
    assert not any(e.startswith("/episode/sponge") for e in rrd.entities)
    custom = Sponge(300.0, 1.5, 0.4)
    rrd = write(tmp_path, lambda rec: log_episode(rec, exploration, custom), name="b.rrd")
    assert rrd.static[("/episode/sponge", "stiffness")] == [300.0]


def test_exploration_has_no_demonstration_only_entities(explo_rrd):
    for name in ("table", "wipe_path", "normal_force"):
        assert not any(e.startswith(f"/episode/{name}") for e in explo_rrd.entities), name


def test_table_top_is_at_table_height_under_the_whole_path(demo_rrd, demo):
    center = np.array(demo_rrd.static[("/demo/ep3/table", "Boxes3D:centers")][0])
    half = np.array(demo_rrd.static[("/demo/ep3/table", "Boxes3D:half_sizes")][0])
    assert center[2] + half[2] == pytest.approx(0.25, abs=1e-6)
    lo, hi = center[:2] - half[:2], center[:2] + half[:2]
    assert (demo.state[:, :2] >= lo).all() and (demo.state[:, :2] <= hi).all()


def test_default_table_is_the_simulated_table(tmp_path, demo):
    from hapticlog.robots.sim import scene

    assert DEFAULT_TABLE_HEIGHT == scene.DEFAULT_TABLE_HEIGHT
    assert TABLE_CENTRE_XY == scene.TABLE_CENTRE_XY
    assert TABLE_HALF_EXTENTS == scene.TABLE_HALF_EXTENTS
    rrd = write(tmp_path, lambda rec: log_episode(rec, demo, None))
    center = np.array(rrd.static[("/episode/table", "Boxes3D:centers")][0])
    half = np.array(rrd.static[("/episode/table", "Boxes3D:half_sizes")][0])
    assert center[2] + half[2] == pytest.approx(scene.DEFAULT_TABLE_HEIGHT, abs=1e-6)
    np.testing.assert_allclose(center[:2], scene.TABLE_CENTRE_XY, atol=1e-6)
    np.testing.assert_allclose(half[:2], scene.TABLE_HALF_EXTENTS, atol=1e-6)


def test_table_grows_to_cover_a_path_off_the_footprint():
    centre, half = table_box(np.array([[1.2, 0.0], [0.5, -0.1]]))
    assert centre[0] + half[0] == pytest.approx(1.2 + TABLE_MARGIN)
    assert centre[0] - half[0] == pytest.approx(0.30)


def test_wipe_path_is_the_measured_path_of_the_wipe_frames(demo_rrd, demo):
    (wipe,) = demo_rrd.strips("/demo/ep3/wipe_path")
    np.testing.assert_array_equal(wipe, demo.state[EXPLORATION_FRAMES:])


def test_start_frame_shifts_both_timelines(tmp_path, exploration):
    rrd = write(tmp_path, lambda rec: log_episode(rec, exploration, None, start_frame=1000))
    frames, times, _ = rrd.scalars("/episode/wrench/fx")
    np.testing.assert_array_equal(frames, np.arange(1000, 1000 + EXPLORATION_FRAMES))
    np.testing.assert_array_equal(times, lerobot_timestamps_ns(frames))
    frames, _, _ = rrd.temporal[("/episode/phase_state", "StateChange:state")]
    np.testing.assert_array_equal(frames, [1000, 1000 + PRESS_FRAMES])


# -- columns, not loops ------------------------------------------------------------------------


def test_log_episode_sends_columns_not_one_log_per_sample(tmp_path, exploration, demo):
    """The number of rerun calls must not grow with the episode length."""

    def count(ep: Episode) -> tuple[int, int]:
        rec = make_recording("hapticlog_test", tmp_path / f"count{len(ep)}.rrd")
        calls = {"log": 0, "send_columns": 0}
        real_log, real_send = rec.log, rec.send_columns

        def log(*a, **k):
            calls["log"] += 1
            return real_log(*a, **k)

        def send(*a, **k):
            calls["send_columns"] += 1
            return real_send(*a, **k)

        rec.log, rec.send_columns = log, send
        log_episode(rec, ep, SPONGE)
        finish(rec)
        return calls["log"], calls["send_columns"]

    short = make_episode(DEMO_FRAMES // 4 + EXPLORATION_FRAMES, seed=3)
    assert count(short) == count(demo)
    logs, sends = count(demo)
    assert logs < 40 and sends < 20


# -- comparison --------------------------------------------------------------------------------


def test_log_comparison_draws_generated_over_reference_on_shared_parents(tmp_path, demo):
    reference = demo
    generated = Episode(
        demo.force[:2000] + np.array([0, 0, 1.0, 0, 0, 0], np.float32),
        demo.state[:2000] + np.array([0, 0.003, 0], np.float32),
        demo.action[:2000],
        demo.phase[:2000],
    )
    metrics = {}

    def log(rec):
        metrics.update(log_comparison(rec, generated, reference, sponge=SPONGE, reference_sponge=GRID["k1-f1"]))

    rrd = write(tmp_path, log)
    for i, ch in enumerate(WRENCH_NAMES):
        _, _, ref = rrd.scalars(f"/comparison/wrench/{ch}/reference")
        _, _, gen = rrd.scalars(f"/comparison/wrench/{ch}/generated")
        np.testing.assert_array_equal(ref, reference.force[:, i].astype(np.float64))
        np.testing.assert_array_equal(gen, generated.force[:, i].astype(np.float64))
    _, _, nf_ref = rrd.scalars("/comparison/normal_force/reference")
    _, _, nf_gen = rrd.scalars("/comparison/normal_force/generated")
    assert (len(nf_ref), len(nf_gen)) == (DEMO_FRAMES, 2000)
    (ref_path,) = rrd.strips("/comparison/ee_path/reference")
    (gen_path,) = rrd.strips("/comparison/ee_path/generated")
    np.testing.assert_array_equal(ref_path, reference.state)
    np.testing.assert_array_equal(gen_path, generated.state)
    _, pts = rrd.points("/comparison/ee/generated")
    np.testing.assert_array_equal(pts, generated.state)
    _, _, ph = rrd.scalars("/comparison/phase/generated")
    np.testing.assert_array_equal(ph, generated.phase)
    assert ("/comparison/table", "Boxes3D:centers") in rrd.static
    assert rrd.static[("/comparison/sponge/generated", "name")] == ["k2-f3"]
    assert rrd.static[("/comparison/sponge/reference", "name")] == ["k1-f1"]
    # reference is drawn dimmer than generated, so the two are told apart on the shared plot
    assert (
        rrd.static[("/comparison/wrench/fz/reference", "SeriesLines:colors")]
        != rrd.static[("/comparison/wrench/fz/generated", "SeriesLines:colors")]
    )
    assert metrics["frames_compared"] == 2000
    assert metrics["fz_rmse"] == pytest.approx(1.0, abs=1e-5)
    assert metrics["path_rmse"] == pytest.approx(0.003, abs=1e-6)
    assert rrd.static[("/comparison/summary", "fz_rmse")] == [pytest.approx(1.0, abs=1e-5)]
    assert "1.000 N" in rrd.static[("/comparison/summary", "TextDocument:text")][0]


# -- blueprints and recordings -----------------------------------------------------------------


def _blueprint_views(path: Path) -> list[tuple[str, str, list[str]]]:
    """(name, origin, content queries) of every view in the file's blueprint store."""
    from rerun.experimental import RrdReader

    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    views: dict[str, dict] = defaultdict(dict)
    for chunk in reader.store(store=bp).stream():
        rb = chunk.to_record_batch()
        entity = chunk.entity_path
        if "ViewBlueprint:space_origin" in rb.schema.names:
            views[entity]["origin"] = rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
            views[entity]["name"] = rb.column("ViewBlueprint:display_name").to_pylist()[-1][0]
        if "ViewContents:query" in rb.schema.names:
            views[entity.removesuffix("/ViewContents")]["query"] = rb.column("ViewContents:query").to_pylist()[-1]
    return [(v["name"], v["origin"], v.get("query", [])) for v in views.values()]


def _resolve(query: str, origin: str) -> str:
    q = query.lstrip("+ ").replace("$origin", origin).removesuffix("/**")
    return q


def test_default_blueprint_views_point_at_logged_entities(tmp_path, demo):
    path = tmp_path / "bp.rrd"
    rec = make_recording("hapticlog_test", path, blueprint=default_blueprint("demo/ep3", demo=True))
    log_episode(rec, demo, SPONGE, prefix="demo/ep3")
    finish(rec)
    rrd = Rrd(path)
    views = _blueprint_views(path)
    names = {name for name, _, _ in views}
    assert {"force [N]", "torque [N·m]", "normal force fz [N]", "phase", "end effector", "sponge"} <= names
    for name, origin, queries in views:
        for q in queries or [f"{origin}/**"]:
            target = _resolve(q, origin)
            assert any(e == target or e.startswith(target + "/") for e in rrd.entities), (name, q, target)
    force_view = next(q for n, _, q in views if n == "force [N]")
    assert any("phase_boundaries" in q for q in force_view)  # boundaries show on the force plot
    scene = next(q for n, _, q in views if n == "end effector")
    assert {_resolve(q, "/demo/ep3") for q in scene} >= {"/demo/ep3/ee_path", "/demo/ep3/table", "/demo/ep3/wipe_path"}


def test_exploration_blueprint_has_no_normal_force_panel():
    import rerun.blueprint as rrb

    def view_names(bp: rrb.Blueprint) -> list[str]:
        out, stack = [], list(bp.root_container.contents)
        while stack:
            item = stack.pop()
            if isinstance(item, rrb.View):
                out.append(str(item.name))
            else:
                stack.extend(item.contents)
        return out

    assert "normal force fz [N]" not in view_names(default_blueprint(demo=False))
    assert "normal force fz [N]" in view_names(default_blueprint(demo=True))


def test_comparison_blueprint_views_point_at_logged_entities(tmp_path, demo, exploration):
    path = tmp_path / "cmp.rrd"
    rec = make_recording("hapticlog_test", path, blueprint=comparison_blueprint())
    log_comparison(rec, demo, demo)
    finish(rec)
    rrd = Rrd(path)
    views = _blueprint_views(path)
    assert len(views) >= 9  # fz, six channels, phase, 3D, summary
    for name, origin, queries in views:
        for q in queries or [f"{origin}/**"]:
            target = _resolve(q, origin)
            assert any(e == target or e.startswith(target + "/") for e in rrd.entities), (name, q, target)


def _time_panel_timeline(path: Path) -> str:
    from rerun.experimental import RrdReader

    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    found = []
    for chunk in reader.store(store=bp).stream():
        rb = chunk.to_record_batch()
        if "TimePanelBlueprint:timeline" in rb.schema.names:
            found += [v for v in rb.column("TimePanelBlueprint:timeline").to_pylist() if v]
    assert found, "the blueprint names no timeline"
    return found[-1][0] if isinstance(found[-1], list) else found[-1]


@pytest.mark.parametrize("which", ["episode", "comparison"])
def test_blueprints_open_on_the_timestamp_timeline(tmp_path, demo, which):
    """The time panel shows a timeline the data is on (LeRobot's `timestamp`), not a removed one."""
    path = tmp_path / f"{which}.rrd"
    blueprint = default_blueprint("episode") if which == "episode" else comparison_blueprint()
    rec = make_recording("hapticlog_test", path, blueprint=blueprint)
    if which == "episode":
        log_episode(rec, demo, SPONGE)
    else:
        log_comparison(rec, demo, demo)
    finish(rec)
    timeline = _time_panel_timeline(path)
    assert timeline == TIMESTAMP_TIMELINE
    assert all(timeline in dict(t) for t in Rrd(path).timelines.values())


def test_replay_live_view_logs_on_the_same_timelines_and_values(tmp_path):
    """`hapticlog replay --rrd`'s live rows (one rr.log per playback frame) sit on the columns'
    frame_index and timestamp, so the live view and the replayed episode share one set."""
    from hapticlog.cli.replay import _live_logger

    def log(rec):
        live = _live_logger(rec)
        for i in (0, 3, 29, 2399):
            obs = dict(zip(WRENCH_NAMES, [0, 0, float(i), 0, 0, 0], strict=True)) | {"x": 0.5, "y": 0.0, "z": 0.2}
            live(i, np.array([0.5, 0.0, 0.2]), obs)

    rrd = write(tmp_path, log)
    frames, times, values = rrd.scalars("/live/normal_force")
    np.testing.assert_array_equal(frames, [0, 3, 29, 2399])
    np.testing.assert_array_equal(values, frames)
    np.testing.assert_array_equal(times, lerobot_timestamps_ns(frames))
    for entity in ("/live/normal_force", "/live/commanded", "/live/measured"):
        assert without_log_timelines(rrd.timelines[entity]) == LEROBOT_TIMELINES, entity
    assert times[2] == 289_999_992  # float32(0.29) s, as LeRobot's viewer has it (not 290 ms)


def test_make_recording_needs_somewhere_to_send_data():
    with pytest.raises(ValueError, match="rrd_path"):
        make_recording("hapticlog_test")


def test_make_recording_without_blueprint_writes_recording_only(tmp_path, exploration):
    rrd = write(tmp_path, lambda rec: log_episode(rec, exploration, None))
    assert rrd.num_blueprints == 0
    assert ("/episode/wrench/fx", "Scalars:scalars") in rrd.temporal


# -- `hapticlog view` --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory, exploration, demo) -> Path:
    from hapticlog.dataset.writer import write_dataset

    root = tmp_path_factory.mktemp("ds") / "demo_ds"
    write_dataset(root, "demo", [demo, make_episode(DEMO_FRAMES, seed=9)], [GRID["k1-f1"], SPONGE])
    return root


def run_cli(*args: str):
    from typer.testing import CliRunner

    from hapticlog.cli import app

    return CliRunner().invoke(app, list(args))


def test_view_writes_the_requested_episode_to_rrd(tmp_path, dataset_dir):
    from hapticlog.dataset.reader import HapticDataset

    out = tmp_path / "ep1.rrd"
    result = run_cli("view", str(dataset_dir), "--episode", "1", "--rrd", str(out))
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    expected = HapticDataset.open(dataset_dir).episode(1)
    rrd = Rrd(out)
    for i, ch in enumerate(WRENCH_NAMES):
        _, _, values = rrd.scalars(f"/episode/wrench/{ch}")
        np.testing.assert_array_equal(values, expected.force[:, i].astype(np.float64))
    np.testing.assert_array_equal(rrd.strips("/episode/ee_path")[0], expected.state)
    _, _, ph = rrd.scalars("/episode/phase")
    np.testing.assert_array_equal(ph, expected.phase)
    assert rrd.static[("/episode/sponge", "name")] == ["k2-f3"]
    assert ("/episode/table", "Boxes3D:centers") in rrd.static
    assert rrd.num_blueprints == 1


def test_timelines_match_lerobot_dataset_viz_frame_for_frame(tmp_path, dataset_dir):
    """LeRobot's own viewer on the same dataset episode: `lerobot-dataset-viz --save 1` writes its
    .rrd, `hapticlog view` writes hapticlog's; both have the same timelines (names and kinds) and
    give each frame the same frame_index and timestamp, checked on the frames themselves (LeRobot's
    `action` and `state` at frame_index k are hapticlog's commanded and measured position at k).
    LeRobot's file holds only action and state: no wrench (docs/lerobot.md)."""
    import shutil
    import subprocess
    import sys

    viz = shutil.which("lerobot-dataset-viz") or str(Path(sys.executable).with_name("lerobot-dataset-viz"))
    out = tmp_path / "lerobot"
    args = ["--repo-id", "hapticlog/demo_ds", "--root", str(dataset_dir), "--episode-index", "1"]
    done = subprocess.run(
        [viz, *args, "--save", "1", "--output-dir", str(out), "--num-workers", "0"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    (lerobot_path,) = out.glob("*.rrd")
    result = run_cli("view", str(dataset_dir), "--episode", "1", "--rrd", str(tmp_path / "hapticlog.rrd"))
    assert result.exit_code == 0, result.output
    lerobot, ours = Rrd(lerobot_path), Rrd(tmp_path / "hapticlog.rrd")

    assert {e for e, _ in lerobot.temporal} == {"/action", "/state"}  # what LeRobot's viewer shows
    for entity in ("/action", "/state"):
        assert without_log_timelines(lerobot.timelines[entity]) == LEROBOT_TIMELINES, entity
    for entity, timelines in ours.timelines.items():  # send_columns rows: no log_time, log_tick
        assert dict(timelines) == LEROBOT_TIMELINES, entity

    frames, times, _ = lerobot.temporal[("/action", "Scalars:scalars")]
    np.testing.assert_array_equal(frames, np.arange(DEMO_FRAMES))
    for entity, theirs in (("/episode/commanded", "/action"), ("/episode/ee", "/state")):
        our_frames, our_times, positions = ours.temporal[(entity, "Points3D:positions")]
        their_frames, their_times, values = lerobot.temporal[(theirs, "Scalars:scalars")]
        np.testing.assert_array_equal(our_frames, their_frames)
        np.testing.assert_array_equal(our_times, their_times)
        np.testing.assert_array_equal(np.array([p[0] for p in positions]), np.array(values, dtype=np.float32))
    np.testing.assert_array_equal(ours.scalars("/episode/wrench/fz")[1], times)


def test_view_out_of_range_episode_names_the_valid_range(dataset_dir, tmp_path):
    from hapticlog.cli.view import view

    with pytest.raises(HapticlogError, match=r"0\.\.1"):
        view(dataset_dir, episode=2, rrd=tmp_path / "x.rrd")
    with pytest.raises(HapticlogError, match="out of range"):
        view(dataset_dir, episode=-1, rrd=tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()


def test_view_missing_dataset_is_a_one_line_error(tmp_path):
    from hapticlog.cli.view import view

    with pytest.raises(HapticlogError, match="does not exist"):
        view(tmp_path / "nope", episode=0, rrd=tmp_path / "x.rrd")


def test_view_without_rrd_spawns_a_viewer(dataset_dir, tmp_path, monkeypatch):
    """No --rrd means spawn=True; the spawn itself is replaced by a file so no viewer starts."""
    from hapticlog.cli.view import view

    seen = {}
    real = make_recording

    def fake(application_id, rrd_path=None, spawn=False, **kwargs):
        seen.update(rrd_path=rrd_path, spawn=spawn)
        return real(application_id, tmp_path / "spawned.rrd", False, **kwargs)

    import hapticlog.viz.stream as viz_stream

    monkeypatch.setattr(viz_stream, "make_recording", fake)
    # view refuses to spawn without a reachable X server (it connects to the display's socket): one
    # listens here on a free display's abstract socket; the spawn itself is faked.
    import os
    import socket

    n = next(n for n in range(90, 200) if not os.path.exists(f"/tmp/.X11-unix/X{n}"))
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(f"\0/tmp/.X11-unix/X{n}")
    server.listen(1)
    monkeypatch.setenv("DISPLAY", f":{n}")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with server:
        view(dataset_dir, episode=0)
    assert seen == {"rrd_path": None, "spawn": True}
    assert len(Rrd(tmp_path / "spawned.rrd").scalars("/episode/wrench/fz")[2]) == DEMO_FRAMES
