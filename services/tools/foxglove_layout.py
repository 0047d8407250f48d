"""A Foxglove layout for a recording of one cell, made with the ``foxglove-sdk`` layout API: the 3D
panel on the recorder's scene (fixed frame ``world``), and plots of the robot's clearance to the
person, the decided point and the hand's height against its prediction, with the trial summaries
as raw messages. ``deploy/foxglove/hapticflow.json`` is this for ``cell0`` (``hapticflow
foxglove-layout`` writes it again; a test holds the file to it)."""

from __future__ import annotations

from foxglove.layouts import (
    Layout,
    PlotConfig,
    PlotPanel,
    PlotSeries,
    RawMessagesConfig,
    RawMessagesPanel,
    SplitContainer,
    SplitItem,
    ThreeDeeConfig,
    ThreeDeePanel,
)

from schemas import keys


def _plot(title: str, *series: tuple[str, str], step: bool = False) -> PlotPanel:
    paths = [
        PlotSeries(value=path, label=label, line_interpolation="step" if step else "linear", enabled=True)
        for label, path in series
    ]
    return PlotPanel(title=title, config=PlotConfig(paths=paths, show_legend=True))


def layout(cell: str = "cell0") -> Layout:
    state, target = keys.EXECUTOR_STATE.key(cell), keys.SELECTOR_TARGET.key(cell)
    frame, hand = keys.TRACKER_FRAME.key(cell), keys.PREDICTOR_HAND.key(cell)
    three_d = ThreeDeePanel(
        title=f"{cell}: the cell", config=ThreeDeeConfig(fixed_frame="world", follow_tf="world")
    )
    plots = SplitContainer(
        direction="column",
        items=[
            SplitItem(
                content=_plot(
                    "clearance to the person, m", ("prop to human sphere", f"{state}.human_distance_m")
                )
            ),
            SplitItem(content=_plot("decided point", ("point", f"{target}.point"), step=True)),
            SplitItem(
                content=_plot(
                    "hand height, m", ("hand z", f"{frame}.hand[2]"), ("predicted z", f"{hand}.mean[2]")
                )
            ),
            SplitItem(
                content=RawMessagesPanel(config=RawMessagesConfig(topic_path=keys.RECORDER_TRIAL.key(cell)))
            ),
        ],
    )
    return Layout(
        content=SplitContainer(
            direction="row",
            items=[SplitItem(proportion=2, content=three_d), SplitItem(proportion=1, content=plots)],
        )
    )
