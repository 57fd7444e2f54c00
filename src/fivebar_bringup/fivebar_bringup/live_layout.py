"""The Foxglove layout shipped with the suite (config/foxglove_layout.json), made here with
foxglove-sdk's layout classes:

    python -m fivebar_bringup.live_layout [--namespace NS] > layout.json

Left: the linkage (3D panel on fivebar/markers, frame base, seen from above) over the drives'
diagnostics. Right: the motor torques (joint_states effort, N m), the tracking error (mm) and
kappa_2 with its zero dashed, against the messages' header stamps (sim time), then the planner's
status. The torques, markers and diagnostics are recorded topics, so the same layout plays an
MCAP recording back; the error and kappa_2 are /fivebar/live, which the live view derives."""
from __future__ import annotations

import argparse
import json

from .live_series import LIVE_TOPIC


def layout(namespace: str = ""):
    """The layout (a foxglove.layouts.Layout) for the robot under /namespace ("" the root)."""
    import foxglove.layouts as fl

    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""

    def topic(name):
        return name if name.startswith("/") else f"{ns}/{name}"

    js, live = topic("joint_states"), topic(LIVE_TOPIC)

    def series(path, label, color, dashed=False, stamp="headerStamp"):
        return fl.PlotSeries(value=path, label=label, color=color, timestamp_method=stamp,
                             line_style="dashed" if dashed else None)

    def plot(title, paths, unit):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=paths, y_axis_label=unit, show_legend=True, legend_display="top",
            time_range="all"))

    linkage = fl.ThreeDeePanel(title="linkage", config=fl.ThreeDeeConfig(
        follow_tf="base", fixed_frame="base",
        camera_state=fl.ThreeDeeCameraState(distance=1.2, perspective=False, phi=0.0,
                                            target=(0.0, 0.25, 0.0), theta_offset=0.0),
        topics={topic("fivebar/markers"): fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    diagnostics = fl.DiagnosticsSummaryPanel(title="drives' diagnostics",
                                             config=fl.DiagnosticsSummaryConfig(
                                                 topic_to_render="/diagnostics",
                                                 sort_by_level=True))
    torques = plot("motor torques", [series(f"{js}.effort[0]", "tau_1", "#3366e6"),
                                     series(f"{js}.effort[1]", "tau_2", "#e69900")], "N m")
    error = plot("tracking error |C - C_plan|",
                 [series(f"{live}.error", "error", "#cc2222")], "m")
    kappa = plot("kappa_2 (type 2 measure)", [series(f"{live}.kappa2", "kappa_2", "#339933"),
                                              series(f"{live}.zero", "0", "#888888", True)], "1")
    status = fl.RawMessagesPanel(title="planner status", config=fl.RawMessagesConfig(
        topic_path=topic("fivebar/planner_status"), expansion="all"))

    def column(*items):
        return fl.SplitContainer(direction="column",
                                 items=[fl.SplitItem(proportion=p, content=c) for p, c in items])

    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=column((2, linkage), (1, diagnostics))),
        fl.SplitItem(proportion=1, content=column((1, torques), (1, error), (1, kappa),
                                                  (0.5, status)))]))


def layout_json(namespace: str = "") -> str:
    """The layout as the JSON text Foxglove imports (Layouts > Import from file)."""
    return json.dumps(json.loads(layout(namespace).to_json()), indent=2, sort_keys=True) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m fivebar_bringup.live_layout",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--namespace", default="", help="the robot's namespace")
    print(layout_json(ap.parse_args(argv).namespace), end="")


if __name__ == "__main__":
    main()
