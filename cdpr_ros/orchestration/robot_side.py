"""The one switch between the simulated robot and the hardware side of the graph.

``sim``: ``sim_node`` (plant, safety boundary and state in one process). ``servo``:
``servo_driver`` (the safety boundary over a servo bus; its ``bus`` parameter picks the
simulated bus or the real Dynamixel one) plus ``state_estimator`` (cable lengths to the
end-effector state). Both publish ``cdpr/state`` and take ``cdpr/cable_forces``, so the
controllers, trajectory publisher and recorder are the same nodes with the same parameters.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.orchestration.graph import NodeProcess

ROBOT_SIDES = ("sim", "servo")
STATUS_NAMES = {"sim": "cdpr/sim_node", "servo": "cdpr/servo_driver"}
"""The /diagnostics status of the node that holds the robot's command counters."""


def robot_side_nodes(side: str, params_file: Path | None = None, **common: Any
                     ) -> list[NodeProcess]:
    """The robot side's processes for ``side`` (``common``: NodeProcess keywords)."""
    if side == "sim":
        return [NodeProcess("sim_node", params_file=params_file, **common)]
    if side == "servo":
        return [NodeProcess("servo_driver", params_file=params_file,
                            params={"autostart": True}, **common),
                NodeProcess("state_estimator", params_file=params_file, **common)]
    raise ValueError(f"robot side {side!r}: expected one of {', '.join(ROBOT_SIDES)}")
