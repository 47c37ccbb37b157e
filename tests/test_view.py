"""Issue 11, items 1-2: the run log opens in Foxglove's 3D panel (well-known schemas, checked by name
and content), the shipped layout, and the live WebSocket server checked with a client."""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from forcetrack.cli import main
from forcetrack.io.results import ARM_COLUMNS, ARM_UNITS
from forcetrack.log import read_log, read_mcap_log
from forcetrack.view.layout import layout_json, shipped_layout
from forcetrack.view.live import LiveView
from forcetrack.view.scene import (ARROW_PER_FD, SCENE_RATE, TOPIC_FORCE, TOPIC_SCENE, TOPIC_STATE,
                                   TOPIC_TF)
from foxglove_decode import decode, frame_pose, quat_mat
from live_client import collect

#: the UR5e's bodies, as the model names them, and the tool frame
ARM_FRAMES = {"base", "link1", "link2", "link3", "link4", "link5", "link6", "ft_sensor", "tool", "tcp"}


def _mcap(path: Path) -> tuple[dict, dict, list]:
    """(channels by id, schemas by id, messages) of a complete MCAP file, with the mcap reader."""
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in r.iter_messages()]
    return summary.channels, summary.schemas, msgs


def _quat_wxyz_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return quat_mat(SimpleNamespace(x=x, y=y, z=z, w=w))


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default run (`forcetrack run`), its MCAP."""
    out = tmp_path_factory.mktemp("run")
    assert main(["run", "--out", str(out)]) == 0
    return out / "paper-ur5e-curved.mcap"


def test_default_run_log_has_foxglove_channels(default_run: Path) -> None:
    channels, schemas, msgs = _mcap(default_run)
    by_topic = {ch.topic: (ch.message_encoding, schemas[ch.schema_id]) for ch in channels.values()}
    assert by_topic[TOPIC_TF][0] == "protobuf" and by_topic[TOPIC_TF][1].name == "foxglove.FrameTransforms"
    for topic in (TOPIC_SCENE, TOPIC_FORCE):
        assert by_topic[topic][0] == "protobuf" and by_topic[topic][1].name == "foxglove.SceneUpdate"
    assert by_topic[TOPIC_STATE][0] == "json" and by_topic[TOPIC_STATE][1].encoding == "jsonschema"
    counts = {t: sum(1 for m in msgs if m[0] == t) for t in by_topic}
    rows = counts[TOPIC_STATE]
    duration = rows * 0.002
    # transforms and the force at SCENE_RATE of simulated time; the static scene once
    assert counts[TOPIC_SCENE] == 1
    assert abs(counts[TOPIC_TF] - duration * SCENE_RATE) <= 2 and counts[TOPIC_FORCE] == counts[TOPIC_TF]


def test_transforms_put_the_tcp_where_the_log_says(default_run: Path) -> None:
    """Every link of the arm and the TCP are frames of one tree rooted at world; composed, the tree
    gives the TCP pose of the logged joint positions (MuJoCo's forward kinematics, to 1e-9), and so
    the logged TCP pose (tcp_pos; tcp_quat is w, x, y, z) to within the tool's motion over one
    physics step (the simulated arm's state reads the site's pose MuJoCo computed at the start of
    its last physics step)."""
    import forcetrack as ft
    from forcetrack.arm_run import make_backend

    arm = make_backend(ft.load_scenario("paper-ur5e-curved")).arm
    channels, schemas, msgs = _mcap(default_run)
    sch = {ch.topic: schemas[ch.schema_id] for ch in channels.values()}[TOPIC_TF]
    data = read_mcap_log(default_run)
    t_index = {round(t * 1e9): i for i, t in enumerate(data["t"])}
    tfs = [(lt, decode(sch.name, sch.data, payload)) for topic, lt, payload in msgs if topic == TOPIC_TF]
    assert len(tfs) > 100
    frames = {tr.child_frame_id for tr in tfs[0][1].transforms}
    assert frames == ARM_FRAMES
    worst_p = worst_R = near_p = near_R = 0.0
    for lt, tf in tfs[::10]:
        i = t_index[lt]
        p, R = frame_pose(tf, "tcp")
        p_fk, R_fk = arm.fk(data["q"][i])
        worst_p = max(worst_p, float(np.abs(p - p_fk).max()))
        worst_R = max(worst_R, float(np.abs(R - R_fk).max()))
        near_p = max(near_p, float(np.abs(p - data["tcp_pos"][i]).max()))
        near_R = max(near_R, float(np.abs(R - _quat_wxyz_mat(data["tcp_quat"][i])).max()))
        stamp = tf.transforms[0].timestamp
        assert stamp.seconds * 10**9 + stamp.nanos == lt  # stamped with the run's time
    assert worst_p < 1e-9 and worst_R < 1e-9
    assert near_p < 1e-4 and near_R < 1e-3


def test_scene_has_the_arm_the_part_the_pad_and_the_force(default_run: Path) -> None:
    channels, schemas, msgs = _mcap(default_run)
    sch = {ch.topic: schemas[ch.schema_id] for ch in channels.values()}
    static = [decode(sch[TOPIC_SCENE].name, sch[TOPIC_SCENE].data, p) for t, _, p in msgs if t == TOPIC_SCENE][0]
    ents = {e.id: e for e in static.entities}
    assert {"part", "pad"} <= set(ents)
    arm = [e for k, e in ents.items() if k.startswith("arm/")]
    assert {e.frame_id for e in arm} >= {"link1", "link2", "link3", "link4", "link5", "link6"}
    assert all(e.frame_locked for e in arm)
    part = ents["part"]
    assert part.frame_id == "world" and len(part.triangles[0].points) > 1000
    assert len(part.triangles[0].indices) % 3 == 0 and max(part.triangles[0].indices) < len(part.triangles[0].points)
    # the part's top in the world: the curved part's apex is 0.2 m high where the scenario puts it
    zs = [pt.z for pt in part.triangles[0].points]
    assert max(zs) == pytest.approx(0.2, abs=1e-9)
    assert "told surface" not in ents  # told the real part: not drawn twice
    # the force arrow: on the tcp, along its z, as long as 0.1 m per F_d
    data = read_mcap_log(default_run)
    t_index = {round(t * 1e9): i for i, t in enumerate(data["t"])}
    arrows = [(lt, decode(sch[TOPIC_FORCE].name, sch[TOPIC_FORCE].data, p)) for t, lt, p in msgs if t == TOPIC_FORCE]
    checked = 0
    for lt, upd in arrows[::25]:
        (ent,) = upd.entities
        assert ent.frame_id == "tcp" and ent.id == "force"
        fd_arrow, f_arrow = ent.arrows
        i = t_index[lt]
        F, F_d = data["F_true"][i], data["F_d"][i]
        assert fd_arrow.shaft_length + fd_arrow.head_length == pytest.approx(ARROW_PER_FD, rel=1e-9)
        assert f_arrow.shaft_length + f_arrow.head_length == pytest.approx(max(F, 0.0) / F_d * ARROW_PER_FD,
                                                                           rel=1e-9, abs=1e-12)
        checked += F > 1.0
    assert checked > 5


def test_told_flat_draws_the_told_surface(tmp_path: Path) -> None:
    from forcetrack.scenario import load_builtin_scenario
    from forcetrack.view.scene import ArmScene

    sc = load_builtin_scenario("paper-ur5e-curved", {"workpiece.reference": "flat"})
    scene = ArmScene.for_scenario(sc)
    from foxglove.messages import SceneUpdate

    sch = SceneUpdate.get_schema()
    ents = {e.id: e for e in decode(sch.name, sch.data, scene.static_scene(0.0).encode()).entities}
    told = ents["told surface"]
    assert {round(p.z, 12) for p in told.triangles[0].points} == {0.2}  # a plane at the part's apex
    assert told.triangles[0].color.a < 1


def _told_points(update) -> np.ndarray:
    from foxglove.messages import SceneUpdate

    sch = SceneUpdate.get_schema()
    ents = {e.id: e for e in decode(sch.name, sch.data, update.encode()).entities}
    return np.array([(p.x, p.y, p.z) for p in ents["told surface"].triangles[0].points])


def test_told_offset_draws_the_told_surface_off_the_part() -> None:
    """The told surface is where the task puts it: told the real part 3 mm off it
    (``workpiece.reference_offset``), it is drawn 3 mm out along the part's normal (before, it was
    not drawn at all: the same surface as the part)."""
    import forcetrack as ft
    from foxglove.messages import SceneUpdate

    from forcetrack.runtime.build import make_task
    from forcetrack.view.scene import ArmScene

    sc = ft.load_scenario("paper-ur5e-curved", {"workpiece.reference_offset": 0.003})
    task = make_task(sc)
    scene = ArmScene.for_scenario(sc, task)
    pts = _told_points(scene.static_scene(0.0))
    assert max(pts[:, 2]) == pytest.approx(0.203, abs=1e-12)  # the apex, 3 mm above the part's
    # every point 3 mm off the part along its normal: the task's frame at the same point
    part = task.told
    for w in pts[::97]:
        x, y, _ = part.to_local(w)
        # the point came from the part's point (u, v) moved by 3 mm along n: find (u, v) back
        u, v = x, y
        for _ in range(20):
            f, n = part.height_normal(u, v)
            u, v = x - 0.003 * n[0], y - 0.003 * n[1]
        f, n = part.height_normal(u, v)
        q = part.to_world((u + 0.003 * n[0], v + 0.003 * n[1], f + 0.003 * n[2]))
        assert np.allclose(q, w, atol=1e-9)
    # a row's told_offset moves it; the same offset again, or none logged (NaN), does not
    moved = scene.move_told(0.001, 1.0)
    assert max(_told_points(moved)[:, 2]) == pytest.approx(0.201, abs=1e-12)
    assert scene.move_told(0.001, 1.1) is None and scene.move_told(float("nan"), 1.2) is None
    assert max(_told_points(scene.static_scene(2.0))[:, 2]) == pytest.approx(0.201, abs=1e-12)
    sch = SceneUpdate.get_schema()
    gone = decode(sch.name, sch.data, scene.move_told(0.0, 3.0).encode())  # back on the part: deleted
    assert not gone.entities and [d.id for d in gone.deletions] == ["told surface"]
    with pytest.raises(ValueError, match="told_offset"):
        ArmScene(scene.model, [0], 0, -1, -1, None, told_offset=float("inf"))


def test_estimated_run_log_moves_the_told_surface_to_the_contact(tmp_path: Path) -> None:
    """``reference = 'estimated'``: at the approach's touch the told plane moves to the contact
    (``PolishingTask.rebase``). The log's told_offset says so (0 before, -contact_shift after), and
    the MCAP's scene topic carries the moved told surface, stamped at the first row due after it."""
    js = tmp_path / "r.json"
    assert main(["run", "--out", str(tmp_path), "--json", str(js), "--set", "workpiece.reference=estimated",
                 "--set", "run.duration=2.5"]) == 0
    shift = json.loads(js.read_text())["estimate"]["contact_shift"]
    assert 0.004 < shift < 0.012  # the curved part's start lies below the told plane
    data = read_mcap_log(tmp_path / "paper-ur5e-curved.mcap")
    off = np.asarray(data["told_offset"])
    assert off[0] == 0.0 and off[-1] == pytest.approx(-shift, abs=1e-15)
    assert set(np.unique(off)) == {0.0, off[-1]}  # one move, at the touch
    t_move = data["t"][int(np.argmax(off != 0.0))]
    channels, schemas, msgs = _mcap(tmp_path / "paper-ur5e-curved.mcap")
    sch = {ch.topic: schemas[ch.schema_id] for ch in channels.values()}[TOPIC_SCENE]
    scenes = [(lt, decode(sch.name, sch.data, p)) for t, lt, p in msgs if t == TOPIC_SCENE]
    assert len(scenes) == 2  # the static scene, then the told surface moved
    (lt0, static), (lt1, moved) = scenes
    ents = {e.id: e for e in static.entities}
    z0 = {round(p.z, 12) for p in ents["told surface"].triangles[0].points}
    assert z0 == {0.2}  # the told plane where the scenario tells it: at the part's apex
    (told,) = moved.entities
    assert told.id == "told surface" and 0.0 <= lt1 * 1e-9 - t_move <= 1.0 / SCENE_RATE + 1e-9
    assert {round(p.z, 12) for p in told.triangles[0].points} == {round(0.2 - shift, 12)}


def test_a_killed_run_keeps_its_3d_messages(default_run: Path, tmp_path: Path) -> None:
    """The file cut in the middle (a SIGKILL): the rows and the 3D messages of its complete chunks
    are still read front to back."""
    from forcetrack.log import _mcap_records
    from mcap.records import Channel, Message

    cut = tmp_path / "cut.mcap"
    raw = default_run.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])
    rows = read_mcap_log(cut)
    assert 0 < len(rows["t"]) < len(read_mcap_log(default_run)["t"])
    topics, n_tf = {}, 0
    for rec in _mcap_records(cut, [False]):
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message) and topics.get(rec.channel_id) == TOPIC_TF:
            n_tf += 1
    assert n_tf > 10


def test_the_csv_log_has_no_3d_and_runs(tmp_path: Path) -> None:
    import forcetrack as ft

    sc = ft.load_scenario("paper-ur5e-curved", {"run.duration": 0.6})
    ft.simulate(sc, log=tmp_path / "a.csv")
    assert len(read_log(tmp_path / "a.csv")["t"]) == 300


def test_shipped_layout_is_the_generated_one_and_names_the_logs_topics(default_run: Path, tmp_path: Path) -> None:
    text = shipped_layout().read_text(encoding="utf-8")
    assert text == layout_json()
    lay = json.loads(text)
    panels: list[dict] = []

    def walk(node: dict) -> None:
        if node.get("type") == "panel":
            panels.append(node)
        for item in node.get("items", []):
            walk(item["content"])

    walk(lay["content"])
    kinds = [p["panelType"] for p in panels]
    assert sorted(kinds) == ["Plot", "Plot", "StateTransitions", "ThreeDee"]
    fields = [s["value"] for p in panels for s in p["config"].get("paths", [])]
    columns = set(read_mcap_log(default_run))
    for f in fields:
        topic, field = f.rsplit(".", 1)
        assert topic == TOPIC_STATE and field in columns
    three = next(p for p in panels if p["panelType"] == "ThreeDee")
    assert three["config"]["followTf"] == "world"
    assert set(three["config"]["topics"]) == {TOPIC_SCENE, TOPIC_FORCE}
    assert main(["layout", "-o", str(tmp_path / "l.json")]) == 0
    assert (tmp_path / "l.json").read_text(encoding="utf-8") == text


def test_layout_bad_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["layout", "-o", "x.txt"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ends in .json" in err[0]


# -- live -----------------------------------------------------------------------------------------

def test_live_server_serves_the_run_to_a_client() -> None:
    """A client connects, subscribes to every channel and receives the state, the transforms, the
    force and the scene at the live rate (50 Hz of wall time) while the arm runs."""
    import forcetrack as ft
    from forcetrack.arm_run import simulate_arm

    sc = ft.load_scenario("paper-ur5e-curved", {"run.duration": 16.0})
    live = LiveView(ARM_COLUMNS, ARM_UNITS, port=0).start()
    got: dict = {}

    def client() -> None:
        got["r"] = collect(live.url, 60.0)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    try:
        res = simulate_arm(sc, live=live)
    finally:
        live.close()
    th.join(timeout=30)
    r = got["r"]
    assert res.metrics["force_error_rms"] < 0.5
    names = {c["topic"]: c["schemaName"] for c in r.channels.values()}
    assert names == {TOPIC_STATE: "forcetrack.State", TOPIC_TF: "foxglove.FrameTransforms",
                     TOPIC_SCENE: "foxglove.SceneUpdate", TOPIC_FORCE: "foxglove.SceneUpdate"}
    state = r.on(TOPIC_STATE)
    assert len(state) >= 20 and live.published >= len(state)
    rows = [json.loads(p) for _, p, _ in state]
    assert set(rows[0]) == set(ARM_COLUMNS)
    ts = [row["t"] for row in rows]
    assert ts == sorted(ts) and ts[-1] > ts[0]
    # the rate: the publisher takes at most one row per 20 ms of wall time
    arrivals = np.array([w for _, _, w in state])
    gaps = np.diff(arrivals)
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert 20.0 <= rate <= 55.0, rate
    assert np.median(gaps) >= 0.015
    # the transforms decode and put the TCP where that row's state says
    ch = r.channel(TOPIC_TF)
    import base64

    schema = base64.b64decode(ch["schema"])
    tfs = r.on(TOPIC_TF)
    assert len(tfs) >= len(state) - 5  # (a channel subscribed to a little later than the state)
    by_time = {lt: row for (lt, _, _), row in zip(state, rows)}  # one publication: one log time
    pairs = [(payload, by_time[lt]) for lt, payload, _ in tfs if lt in by_time]
    assert len(pairs) >= len(tfs) - 1
    for payload, row in pairs[:: max(len(pairs) // 10, 1)]:
        p, _ = frame_pose(decode(ch["schemaName"], schema, payload), "tcp")
        assert np.allclose(p, row["tcp_pos"], atol=1e-4)  # (tcp_pos: see the test above)
    # live messages carry the wall clock: log times are now, not the run's time
    assert abs(state[-1][0] * 1e-9 - arrivals[-1]) < 5.0
    assert len(r.on(TOPIC_SCENE)) >= 1 and len(r.on(TOPIC_FORCE)) >= 20


def test_live_view_moves_the_told_surface_at_the_contact() -> None:
    """Live, on the wall clock: the told plane of ``reference = 'estimated'`` is drawn where the
    scenario tells it until the approach's touch, and from then on where the contact put it (the
    publisher's scene follows the rows' told_offset)."""
    import base64

    import forcetrack as ft
    from forcetrack.arm_run import simulate_arm

    sc = ft.load_scenario("paper-ur5e-curved", {"run.duration": 3.0, "workpiece.reference": "estimated"})
    live = LiveView(ARM_COLUMNS, ARM_UNITS, port=0).start()
    got: dict = {}
    th = threading.Thread(target=lambda: got.setdefault("r", collect(live.url, 20.0)), daemon=True)
    th.start()
    try:
        res = simulate_arm(sc, live=live, clock="wall")
    finally:
        live.close()
    th.join(timeout=30)
    shift = res.estimate["contact_shift"]
    assert 0.004 < shift < 0.012
    r = got["r"]
    ch = r.channel(TOPIC_SCENE)
    schema = base64.b64decode(ch["schema"])
    heights = []  # the told surface's heights, in the order the client got them
    for _, payload, _ in r.on(TOPIC_SCENE):
        for e in decode(ch["schemaName"], schema, payload).entities:
            if e.id == "told surface":
                heights.append({round(p.z, 12) for p in e.triangles[0].points})
    # (a client that subscribes late may see the told plane only once it has moved)
    moved = {round(0.2 - shift, 12)}
    first = heights.index(moved)
    assert all(h == {0.2} for h in heights[:first]) and all(h == moved for h in heights[first:])


def test_live_port_taken_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["run", "--live", str(port), "--set", "run.duration=0.5"]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert len(err) == 1 and f"--live {port}" in err[0] and "another port" in err[0]


def test_live_needs_an_arm(capsys: pytest.CaptureFixture[str]) -> None:
    for args in (["--live"], ["--live", "0"]):
        assert main(["run", "paper-curved-case2", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == ["forcetrack: --view, --render and --live need an arm plant (robot.plant = 'ur5e' or 'mjcf')"]


def test_live_view_writes_a_row_only_when_a_publication_is_due() -> None:
    """append() on the loop's thread writes at most one row per 1/rate s into the shared block (a
    seqlock: its counter even once the row is complete) and drops the others without touching
    it; the loop may reuse its buffers."""
    with LiveView(ARM_COLUMNS, ARM_UNITS, port=0, rate=1e-3) as live:  # one row per 1000 s
        q = np.arange(6.0)
        row = {c: 0.5 for c in ARM_COLUMNS} | {"q": q, "tcp_pos": np.ones(3), "tcp_quat": np.ones(4),
                                                "wrench": np.zeros(6)}
        live.append(row)
        buf = live._buf
        assert buf[0] == 2.0  # written once, complete
        i = next(off for c, off, n in live._layout if c == "q")
        assert np.array_equal(buf[i:i + 6], np.arange(6.0))
        q[:] = -1.0  # the loop reuses its buffer: the block is unchanged
        live.append(row)
        assert buf[0] == 2.0 and np.array_equal(buf[i:i + 6], np.arange(6.0))


def test_live_rate_must_be_positive() -> None:
    from forcetrack.errors import ForcetrackError

    with pytest.raises(ForcetrackError, match="live rate = 0"):
        LiveView(ARM_COLUMNS, rate=0.0)


def test_a_robot_run_draws_the_same_arm_from_its_joints(default_run: Path, tmp_path: Path) -> None:
    """A backend with no MuJoCo model of its own (here the replay of the default run, as a robot):
    the 3D view is built from the arm and part the scenario names, and its transforms are those of
    the in-process run at the same times (the same joints)."""
    import forcetrack as ft
    from forcetrack.arm_run import simulate_arm
    from forcetrack.backends.replay import ReplayBackend

    sc = ft.load_scenario("paper-ur5e-curved", {"run.duration": 2.0})
    log = tmp_path / "replayed.mcap"
    simulate_arm(sc, backend=ReplayBackend(str(default_run)), log=log)
    got = {}
    for path in (default_run, log):
        channels, schemas, msgs = _mcap(path)
        sch = {ch.topic: schemas[ch.schema_id] for ch in channels.values()}[TOPIC_TF]
        got[path] = {lt: frame_pose(decode(sch.name, sch.data, p), "tcp")[0] for t, lt, p in msgs if t == TOPIC_TF}
    common = sorted(set(got[default_run]) & set(got[log]))
    assert len(common) > 50
    for lt in common[::10]:
        assert np.array_equal(got[default_run][lt], got[log][lt])


def test_real_time_runs_serve_live_by_default(capsys: pytest.CaptureFixture[str]) -> None:
    """--realtime, udp:// and ur:// runs serve on 8765 unless --no-live; when 8765 is taken, they say
    so in one line and run without it; sim-clock runs serve only when asked."""
    from forcetrack.cli import _start_live
    from forcetrack.errors import ForcetrackError
    from forcetrack.view.live import DEFAULT_PORT

    assert _start_live(None, False, False) is None
    assert _start_live(None, True, True) is None
    with pytest.raises(ForcetrackError, match="--live and --no-live"):
        _start_live(0, True, True)
    capsys.readouterr()
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", DEFAULT_PORT))
            s.listen()
        except OSError:
            pass  # taken already: the same case
        assert _start_live(None, False, True) is None
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("live: not served (") and "goes on without it" in err[0]
    live = _start_live(None, False, True)
    if live is not None:  # 8765 free again (another program may hold it)
        try:
            assert live.port == DEFAULT_PORT
            assert capsys.readouterr().err == ""  # said at the run's first row, not before
            live.append({c: 0.0 for c in ARM_COLUMNS})
            assert capsys.readouterr().err.startswith(f"live: ws://127.0.0.1:{DEFAULT_PORT} ")
        finally:
            live.close()
