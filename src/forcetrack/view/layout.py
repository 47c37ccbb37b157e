"""The Foxglove layout shipped with forcetrack (``forcetrack/data/foxglove-layout.json``).

Four panels on the topics of a run log and of the live server (``view.scene``): the force against
F_d (true, measured, and the force the law was given), the tool's position along the told normal
(the command X_t, the measured X_a, the surface X_e and X_d), the phase (settle, approach, dwell,
track, retreat), and the 3D view of the arm, the part and the force arrow, fixed to ``world`` (it draws every
``foxglove.FrameTransforms`` topic, ``/forcetrack/tf`` here).
In Foxglove: Layouts -> Import from file. :func:`layout_json` builds it with ``foxglove.layouts``;
the shipped file is its output (a test checks they agree) and ``forcetrack layout -o FILE``
writes it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..task.polishing import PHASES
from .scene import TOPIC_FORCE, TOPIC_SCENE, TOPIC_STATE, WORLD

__all__ = ["layout_json", "shipped_layout", "LAYOUT_FILE"]

LAYOUT_FILE = "foxglove-layout.json"


def layout_json() -> str:
    """The layout as Foxglove's layout JSON."""
    import foxglove.layouts as fl

    s = TOPIC_STATE

    def series(field: str, label: str, color: str, style: str = "solid") -> "fl.PlotSeries":
        return fl.PlotSeries(value=f"{s}.{field}", label=label, color=color, line_style=style)

    force = fl.PlotPanel(title="Force (N)", config=fl.PlotConfig(paths=[
        series("F_d", "F_d", "#7f7f7f", "dashed"), series("F_true", "F true", "#d62728"),
        series("F", "F measured", "#1f77b4"), series("F_ctrl", "F to the law", "#2ca02c")], show_legend=True))
    position = fl.PlotPanel(title="Position along the told normal (m)", config=fl.PlotConfig(paths=[
        series("X_t", "X_t command", "#1f77b4"), series("X_a", "X_a measured", "#ff7f0e"),
        series("X_e", "X_e surface", "#7f7f7f", "dashed"), series("X_d", "X_d", "#2ca02c", "dotted")],
        show_legend=True))
    phase = fl.StateTransitionsPanel(title="Phase (" + ", ".join(f"{i} {p}" for i, p in enumerate(PHASES)) + ")",
                                     config=fl.StateTransitionsConfig(paths=[
                                         fl.StateTransitionsSeries(value=f"{s}.phase", label="phase")]))
    three = fl.ThreeDeePanel(title="Arm, part and force", config=fl.ThreeDeeConfig(
        follow_tf=WORLD, fixed_frame=WORLD, follow_mode="follow-none",
        topics={TOPIC_SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                TOPIC_FORCE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=force), fl.SplitItem(proportion=2, content=position),
        fl.SplitItem(proportion=1, content=phase)])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=plots), fl.SplitItem(proportion=1, content=three)]))
    return layout.to_json() + "\n"


def shipped_layout() -> Path:
    """The path of the layout file installed with the package."""
    return Path(str(resources.files("forcetrack") / "data" / LAYOUT_FILE))
