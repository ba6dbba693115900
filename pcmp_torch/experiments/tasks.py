"""The periodic tasks, kept importable here: they live in :mod:`pcmp_torch.tasks` (library code, below
:mod:`pcmp_torch.runtime`)."""

from ..tasks import TASKS, Task, elbow_task, panda_task, swing_task

__all__ = ["TASKS", "Task", "elbow_task", "panda_task", "swing_task"]
