"""Self-describing module state: each primitive's constructor configuration travels in its ``state_dict``.

A module that mixes in :class:`Configurable` defines ``config()``, its constructor arguments as a plain
dict (numbers, strings, bools, ``None``, tuples: what ``torch.load(..., weights_only=True)`` reads). Its
``state_dict`` then holds ``<prefix>_extra_state = {"version": VERSION, "class": ..., "config": ...}``
(PyTorch's ``get_extra_state`` / ``set_extra_state``), and ``load_state_dict`` refuses a state written
by a differently configured module with a ``ValueError`` naming the first field that differs. The check
runs in a load pre-hook over the module and everything below it (:func:`check_before_load`), so a refused
state changes nothing: no tensor has been copied when the error is raised.
"""

from __future__ import annotations

from typing import Any

VERSION = 1
"""Format version of the extra state (:meth:`pcmp_torch.PCMP.save` files have their own, ``SKILL_VERSION``)."""


def check_config(owner: str, saved: Any, current: dict[str, Any]) -> None:
    """``ValueError`` unless the extra state ``saved`` describes the configuration ``current`` of ``owner``."""
    if not isinstance(saved, dict) or not {"version", "class", "config"} <= set(saved):
        raise ValueError(f"{owner}: the saved extra state is not a pcmp_torch configuration ({saved!r})")
    if saved["version"] != VERSION:
        raise ValueError(f"{owner}: saved with format version {saved['version']!r}, this version reads {VERSION}")
    if saved["class"] != owner:
        raise ValueError(f"{owner}: the saved state is of a {saved['class']}")
    config = saved["config"]
    for name in sorted(set(config) | set(current)):
        if name not in config:
            raise ValueError(f"{owner}.{name}: missing from the saved configuration (written by another version?)")
        if name not in current:
            raise ValueError(f"{owner}.{name}: the saved configuration has a field this version does not know")
        if config[name] != current[name]:
            raise ValueError(f"{owner}.{name}: the saved state has {config[name]!r}, this module {current[name]!r}")


EXTRA = "_extra_state"  # the key suffix PyTorch gives get_extra_state's value


def check_before_load(module: Any, state_dict: dict[str, Any], prefix: str, *_: Any) -> None:
    """Load pre-hook (``nn.Module.register_load_state_dict_pre_hook``): check the saved configuration of
    ``module`` and of every :class:`Configurable` below it before anything is copied."""
    for name, sub in module.named_modules(prefix=prefix.rstrip(".")):
        key = f"{name}.{EXTRA}" if name else EXTRA
        if isinstance(sub, Configurable) and key in state_dict:
            check_config(type(sub).__name__, state_dict[key], sub.config())


class Configurable:
    """Mixin for ``nn.Module`` subclasses with a ``config()`` method (module docstring); list it before
    ``nn.Module`` among the bases."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.register_load_state_dict_pre_hook(check_before_load)

    def config(self) -> dict[str, Any]:
        """The constructor arguments that rebuild this module (``type(self)(**config())``)."""
        raise NotImplementedError

    def get_extra_state(self) -> dict[str, Any]:
        return {"version": VERSION, "class": type(self).__name__, "config": self.config()}

    def set_extra_state(self, state: Any) -> None:
        check_config(type(self).__name__, state, self.config())
