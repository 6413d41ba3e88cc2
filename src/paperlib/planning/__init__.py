"""Time-optimal planning: tasks, trajectories, the multi-phase and CPC formulations."""

from paperlib.planning.problem import Task, TaskError
from paperlib.planning.trajectory import PlanningError, Status, Trajectory, validate

__all__ = ["PlanningError", "Status", "Task", "TaskError", "Trajectory", "validate"]
