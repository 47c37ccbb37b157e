"""The live view: a run's channels served while it goes, with ``foxglove-sdk``'s WebSocket server.

:class:`LiveView` is a sink of the runtime loop (``append(row)``, as the run log is). On the loop's
thread ``append`` only looks at the clock and, at most ``rate`` times a second, copies the row
into a one-slot mailbox (a few µs then, ~0.1 µs otherwise); a publisher thread of its own turns
the latest row into the messages and hands them to the server, which encodes and sends them from
its own (Rust) threads. The loop never waits for a client: a slow client loses old messages
(``message_backlog_size``), not the loop's time.

Channels, as in the run log (``view.scene``): ``/forcetrack/state`` (JSON, the log's columns),
``/forcetrack/tf`` (``foxglove.FrameTransforms``), ``/forcetrack/scene`` (``foxglove.SceneUpdate``,
republished every :data:`SCENE_REPEAT` s so a client that joins late gets it) and
``/forcetrack/force``. Live messages carry the wall clock (their log time and the messages' stamps)
so that Foxglove's live plots and 3D panel run in real time; the state's ``t`` is the run's time.
Connect Foxglove to ``ws://127.0.0.1:PORT`` (Open connection -> Foxglove WebSocket), with the
layout ``forcetrack layout`` writes.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ForcetrackError
from .scene import TOPIC_FORCE, TOPIC_SCENE, TOPIC_STATE, TOPIC_TF, force_of

__all__ = ["LiveView", "DEFAULT_PORT", "LIVE_RATE", "SCENE_REPEAT"]

#: Foxglove's default WebSocket port
DEFAULT_PORT = 8765
#: Hz (wall clock) at which the latest row is published
LIVE_RATE = 50.0
#: s between two publications of the static scene
SCENE_REPEAT = 1.0
#: SCHED_FIFO priority of the publisher thread (the real-time loops run at 80)
PUBLISHER_PRIORITY = 20


class LiveView:
    """Serve a run live (see the module docstring). ``columns``/``units``: the state's fields;
    ``scene``: an :class:`~forcetrack.view.scene.ArmScene` for the 3D view (None: the state only);
    ``port`` 0 picks a free one (:attr:`port` tells which). Bind errors (the port taken, a bad host)
    are one-line :class:`ForcetrackError`. ``start()`` before the run, ``close()`` after (or use it
    as a context manager)."""

    def __init__(self, columns: Sequence[str], units: Mapping[str, str] | None = None, *, scene: Any = None,
                 host: str = "127.0.0.1", port: int = DEFAULT_PORT, rate: float = LIVE_RATE,
                 name: str = "forcetrack") -> None:
        if not rate > 0:
            raise ForcetrackError(f"live rate = {rate}: must be > 0 Hz")
        self.columns, self.units = list(columns), dict(units or {})
        self.scene, self.host, self.requested_port = scene, host, int(port)
        self.period = 1.0 / float(rate)
        self.name = name
        self.port: int | None = None
        self.published = 0  # rows published
        self._due = 0.0
        self._row: dict[str, Any] | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._error: BaseException | None = None
        #: what the publisher thread's scheduling request was granted (one line)
        self.scheduling = ""

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> "LiveView":
        import foxglove

        from ..log import state_schema

        ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.requested_port,
                                                 context=ctx)
        except Exception as exc:  # noqa: BLE001 - the SDK's bind error, as one line
            raise ForcetrackError(f"--live {self.requested_port}: cannot serve on {self.host}:{self.requested_port} "
                                  f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); give another "
                                  "port (0: any free one)") from None
        self.port = int(self._server.port)
        self._ctx = ctx
        self._state = foxglove.Channel(TOPIC_STATE, schema=state_schema(self.columns, None, self.units),
                                       message_encoding="json", context=ctx)
        scene, self.scene = self.scene, None
        if scene is not None:
            self.set_scene(scene)
        self._thread = threading.Thread(target=self._run, name="forcetrack-live", daemon=True)
        self._thread.start()
        return self

    def set_scene(self, scene: Any) -> None:
        """Add the 3D view (an :class:`~forcetrack.view.scene.ArmScene` of its own: the scene's
        kinematics data is not shared with the run log's) before the run's first row."""
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        if scene is None:
            return
        scene.static_scene(time.time())  # built here, before the run, not on the publisher's time
        if self._server is None:
            self.scene = scene
            return
        self._tf = FrameTransformsChannel(TOPIC_TF, context=self._ctx)
        self._scene = SceneUpdateChannel(TOPIC_SCENE, context=self._ctx)
        self._force = SceneUpdateChannel(TOPIC_FORCE, context=self._ctx)
        self.scene = scene
        self._wake.set()

    # -- the loop's thread --------------------------------------------------------------------
    def append(self, row: Mapping[str, Any]) -> None:
        """Offer one row: kept (copied) if a publication is due, else dropped."""
        now = time.monotonic()
        if now < self._due:
            return
        self._due = now + self.period
        self._row = {c: (np.array(v, dtype=float) if isinstance(v, (np.ndarray, list, tuple)) else v)
                     for c, v in row.items()}
        self._wake.set()

    def close(self) -> None:
        """Stop publishing and the server (idempotent)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._server is not None:
            try:
                self._server.stop()
            finally:
                self._server = None

    def __enter__(self) -> "LiveView":
        return self.start() if self._server is None else self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- the publisher thread -----------------------------------------------------------------
    def _run(self) -> None:
        from ..realtime import set_fifo

        # below the loop's priority (80), above ordinary processes: this thread holds the GIL for
        # a fraction of a millisecond per publication, and must not be preempted while it does
        self.scheduling = set_fifo(PUBLISHER_PRIORITY)
        next_scene = 0.0
        while not self._stop.is_set():
            self._wake.wait(timeout=SCENE_REPEAT)
            self._wake.clear()
            row, self._row = self._row, None
            now = time.time()
            scene = self.scene
            try:
                if scene is not None and time.monotonic() >= next_scene:
                    self._scene.log(scene.static_scene(now), log_time=time.time_ns())
                    next_scene = time.monotonic() + SCENE_REPEAT
                if row is not None:
                    self._publish(row, now, scene)
            except Exception as exc:  # noqa: BLE001 - the view must never stop the run
                self._error = exc
                return

    def _publish(self, row: Mapping[str, Any], now: float, scene: Any) -> None:
        ns = time.time_ns()
        self._state.log({c: _json_value(row[c]) for c in self.columns if c in row}, log_time=ns)
        if scene is not None and "q" in row:
            self._tf.log(scene.transforms(now, row["q"]), log_time=ns)
            F_d = float(np.ravel(row.get("F_d", math.nan))[0])
            self._force.log(scene.force_arrow(now, force_of(row), F_d), log_time=ns)
        self.published += 1

    @property
    def error(self) -> BaseException | None:
        """What stopped the publisher, if anything did (the run goes on without it)."""
        return self._error


def _json_value(v: Any) -> Any:
    """A JSON value: NaN and +-inf as null (JSON has neither)."""
    if isinstance(v, np.ndarray):
        return [x if math.isfinite(x) else None for x in v.tolist()]
    x = float(v)
    return x if math.isfinite(x) else None
