"""MuJoCo's warnings of a run: into a file of the run's output directory, and kept for the run's verdict.

MuJoCo reports a simulation that went wrong (``Nan, Inf or huge value in QACC at DOF 3. The simulation
is unstable. Time = 12.3450.``) by a warning: by default printed and appended to ``MUJOCO_LOG.TXT`` in
the working directory, while the simulation resets itself and goes on. :class:`SimulatorLog` installs
its own handler (``mujoco.set_mju_user_warning``) for the duration of a ``with`` block: each warning is
appended to ``path`` and kept in :attr:`SimulatorLog.messages`, so that a command-line run can end
non-zero, naming the time and the joint (:meth:`SimulatorLog.problem`). The handler costs nothing per
step: MuJoCo calls it only when it warns.
"""

from __future__ import annotations

import re
from pathlib import Path

import mujoco

_DOF = re.compile(r"\bDOF (\d+)\b")


class SimulatorLog:
    """Collect MuJoCo's warnings into ``path`` while the ``with`` block runs (module docstring).

    Parameters
    ----------
    path : str or Path
        The log file (created, or appended to, on the first warning only).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.messages: list[str] = []
        self._previous = None

    def _warn(self, message: str) -> None:
        self.messages.append(message)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as fh:
            fh.write(f"WARNING: {message}\n")

    def __enter__(self) -> SimulatorLog:
        self._previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self._warn)
        return self

    def __exit__(self, *exc: object) -> None:
        mujoco.set_mju_user_warning(self._previous)

    def problem(self, model: mujoco.MjModel | None = None) -> str | None:
        """``None`` when MuJoCo did not warn, else the first warning, with the joint named for a message
        about a DOF when ``model`` is given."""
        if not self.messages:
            return None
        first = self.messages[0]
        found = _DOF.search(first)
        if model is not None and found and int(found.group(1)) < model.nv:
            first += f" (joint {model.joint(int(model.dof_jntid[int(found.group(1))])).name!r})"
        more = len(self.messages) - 1
        return first + (f"; {more} more warning(s) in {self.path}" if more else f"; see {self.path}")
