"""The Foxglove layout shipped in ``docs/foxglove-layout.json``: the paper's Figs. 13-14
from a run's log or its live view, built with the SDK's layout types
(``foxglove.layouts``) so it stays a layout Foxglove reads.

- top: per hop, the demanded and achieved period (``/hop.demand_s``, ``/hop.period_s``);
- middle: the stance command ``V_c`` per hop (``/hop.v_c``), and whether it saturated;
- bottom: the phase and the two valve commands each tick (``/state.phase``,
  ``/command.hip_v``, ``/command.knee_v``), beside the ``/events`` log.

Regenerate with ``python -m hopper_rt.mcaplog.layout > docs/foxglove-layout.json`` (a test
checks the shipped file is what this builds, and that every path names a real field).
"""

from __future__ import annotations

import json

__all__ = ["PLOTTED", "foxglove_layout"]

#: Every (topic, field) the layout plots.
PLOTTED = (("/hop", "demand_s"), ("/hop", "period_s"), ("/hop", "v_c"),
           ("/hop", "saturated"), ("/state", "phase"), ("/command", "hip_v"),
           ("/command", "knee_v"))


def foxglove_layout() -> dict:
    """The layout as a JSON-able dict."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]], y_label: str) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
            y_axis_label=y_label, show_legend=True))

    periods = plot("Hop period vs demand (Fig. 13)",
                   [("/hop.demand_s", "demanded period"), ("/hop.period_s", "hop period")],
                   "s")
    command = plot("Stance command V_c (Fig. 13)",
                   [("/hop.v_c", "V_c"), ("/hop.saturated", "saturated")], "V")
    valves = plot("Phase and valve commands (Fig. 14)",
                  [("/state.phase", "phase (0 flight, 1 stance)"),
                   ("/command.hip_v", "hip valve"), ("/command.knee_v", "knee valve")], "V")
    events = fl.LogPanel(title="Events", config=fl.LogConfig(topic_to_render="/events"))
    layout = fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=periods),
        fl.SplitItem(proportion=1, content=command),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=2, content=valves),
            fl.SplitItem(proportion=1, content=events),
        ])),
    ]))
    return json.loads(layout.to_json())


if __name__ == "__main__":
    print(json.dumps(foxglove_layout(), indent=1))
