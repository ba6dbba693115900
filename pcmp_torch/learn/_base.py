"""Optimizer-like base for the on-line learning rules (docs/design.md, section 'Optimizer-like learners').

A learner holds a reference to the module it trains, owns its own state tensors and updates the
module's weights in place under ``torch.no_grad()``. ``state_dict()`` stores the learner's state and
configuration; ``load_state_dict()`` refuses a state whose configuration or shapes do not match.
"""

from __future__ import annotations

from typing import Any

import torch


class OnlineLearner:
    """Common ``state_dict`` handling; subclasses list their tensors in ``_state_names`` and their
    configuration in ``_config()``."""

    _state_names: tuple[str, ...] = ()

    def _config(self) -> dict[str, Any]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """Configuration and state tensors (cloned)."""
        return {
            "config": self._config(),
            "state": {k: getattr(self, k).detach().clone() for k in self._state_names},
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; raises ``ValueError`` on a mismatched configuration or shape."""
        if not isinstance(state_dict, dict) or set(state_dict) != {"config", "state"}:
            raise ValueError("state_dict: expected a dict with keys 'config' and 'state'")
        if state_dict["config"] != self._config():
            raise ValueError(f"state_dict: configuration {state_dict['config']} does not match {self._config()}")
        for k in self._state_names:
            new = state_dict["state"].get(k)
            cur = getattr(self, k)
            if not isinstance(new, torch.Tensor) or new.shape != cur.shape:
                raise ValueError(f"state_dict: entry {k!r} missing or of the wrong shape (expected {tuple(cur.shape)})")
            if not bool(torch.isfinite(new).all()):
                raise ValueError(f"state_dict: entry {k!r} contains NaN or infinite values")
            setattr(self, k, new.detach().to(cur).clone())
