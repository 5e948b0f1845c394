"""The live view's Foxglove layout, built with ``foxglove.layouts``; writes bringup/foxglove_layout.json.

    python -m bringup.foxglove_layout          (tests/bringup/test_view.py checks the file is current)

Left: the 3D scene in the world frame (the robot from /robot_description and /tf, the true table,
chairs and bin, the perceived boxes, the dirt grid on the table top, the planned wipe and the
optimized tool path). Right: the camera, the dirt mask, the pad's force against its setpoint, and
every node's /diagnostics.
"""

from __future__ import annotations

from pathlib import Path

import foxglove.layouts as fl

LAYOUT_FILE = Path(__file__).with_name("foxglove_layout.json")

#: What the 3D panel draws, by topic.
SCENE_TOPICS = {
    "/robot_description": fl.BaseRendererUrdfTopicSettings(visible=True),
    "/sim/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True),
    "/perception/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True),
    "/perception/dirt_grid": fl.BaseRendererRosOccupancyGridTopicSettings(visible=True),
    "/planner/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True),
    "/trajopt/tool_path": fl.BaseRendererPosesTopicSettings(visible=True),
    "/lidar/points": fl.BaseRendererPointCloudTopicSettings(visible=False),
}


def layout() -> fl.Layout:
    scene = fl.ThreeDeePanel(
        title="world",
        config=fl.ThreeDeeConfig(fixed_frame="world", follow_tf="world", topics=SCENE_TOPICS),
    )
    camera = fl.ImagePanel(
        title="camera", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic="/camera/color/image_raw"))
    )
    mask = fl.ImagePanel(
        title="dirt mask (table frame)",
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic="/perception/dirt_mask")),
    )
    force = fl.PlotPanel(
        title="normal force (N)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value="/wiper/wrench.wrench.force.z", label="measured"),
                fl.PlotSeries(value="/control/force_setpoint.wrench.force.z", label="setpoint"),
            ],
            show_legend=True,
        ),
    )
    health = fl.DiagnosticsSummaryPanel(title="diagnostics")
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=fl.SplitContainer(
                    direction="row", items=[fl.SplitItem(content=camera), fl.SplitItem(content=mask)]
                )
            ),
            fl.SplitItem(content=force),
            fl.SplitItem(content=health),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row", items=[fl.SplitItem(content=scene, proportion=1.4), fl.SplitItem(content=right)]
        )
    )


def main() -> None:
    LAYOUT_FILE.write_text(layout().to_json() + "\n")
    print(f"wrote {LAYOUT_FILE}")


if __name__ == "__main__":
    main()
