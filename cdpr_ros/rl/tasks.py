"""The task a :class:`~cdpr_ros.rl.task.TaskConfig` names, for the envs and the tools."""

from __future__ import annotations

from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.rl.residual_task import ResidualTrackingTask
from cdpr_ros.rl.task import CDPRTask, TaskConfig
from cdpr_ros.rl.tracking_task import TrackingTask


def make_task(robot: RobotDescription, config: TaskConfig | None = None, n: int = 1,
              seed: int | None = None) -> CDPRTask:
    """The paper's reaching task, reference tracking, or tracking by a residual policy on
    the model-based controller (``config.task``, ``config.base``)."""
    config = config or TaskConfig()
    if config.base != "none":
        return ResidualTrackingTask(robot, config, n, seed)
    cls = TrackingTask if config.task == "track" else CDPRTask
    return cls(robot, config, n, seed)
