"""On-disk cache of the fused step's AOTInductor packages (docs/performance.md, "Start-up").

Building the ``"aoti"`` back end of :class:`~pcmp_torch.fused.FusedStep` (export, Inductor code
generation, a C++ compile) takes 15-20 s on a 2-core machine, longer than many learning runs it serves.
The package depends only on the step's *configuration*, not on the weights, goal or state it is called
with (those are inputs), so one build serves every later step of the same configuration: a sweep of
other frequencies, the next process, each Ray worker on the machine.

The key of an entry (:func:`key`) is a SHA-256 over

* this cache's format, the versions of PyTorch and Python, the machine and the CPU's vector
  capability as PyTorch sees it;
* the source of every module of the ``pcmp_torch`` package (any code change is a new key);
* the default dtype, the Inductor options of the build (``inductor_configs``) and the environment
  variables that change Inductor's settings or its compiler;
* the step's configuration: the pickled skill, controller and FEL (every buffer by value, every
  setting), the control period, the drive, the safety limits and the number of runs, with the tensors
  that are the step's inputs (P-TP and P-DMP weights, goal, FEL counters) reduced to their shape and dtype;
* shape, dtype and device of every argument of the compiled call (without the number of runs for a
  per-run step exported with a symbolic one: one build serves every batch size).

Options set on ``torch._inductor.config`` in the process are not part of the key (Inductor changes
some itself while it builds): give them as the build's ``inductor_configs``, or build with
``cache=False``. A configuration that cannot be pickled (e.g. a module with a lambda attribute) is
not cached (:func:`key` returns ``None``). An entry is checked when it is loaded: the loaded step is run once on
copies of the current arguments beside the eager step, and an entry whose results differ (a stale or
foreign file) is rebuilt with a :class:`RuntimeWarning`.

The cache lives in ``$PCMP_TORCH_CACHE`` if set, else ``$XDG_CACHE_HOME/pcmp_torch`` (default
``~/.cache/pcmp_torch``), folder ``aoti/``; an entry is written to a temporary file and renamed into
place, so concurrent builders (Ray workers) never see half a file. Delete the folder to clear it.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import platform
from collections.abc import Iterable
from pathlib import Path

import torch

FORMAT = 1
"""Version of the key and entry layout (a change makes every old entry unused)."""

_SOURCE_DIGEST: str | None = None


def cache_dir() -> Path:
    """The folder of the cache's packages (not created here)."""
    root = os.environ.get("PCMP_TORCH_CACHE")
    if root:
        return Path(root).expanduser() / "aoti"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "pcmp_torch" / "aoti"


def source_digest() -> str:
    """SHA-256 of the source of every ``pcmp_torch`` module (computed once per process)."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def _environment() -> list[str]:
    return [str(FORMAT), torch.__version__, platform.python_version(), platform.machine(),
            torch.backends.cpu.get_cpu_capability(), str(torch.get_default_dtype()), _inductor_settings()]


def _inductor_settings() -> str:
    """The environment variables that change Inductor's settings (not those of cache locations, which
    change no code; Inductor sets its own) and the compiler's."""
    return repr(sorted((k, v) for k, v in os.environ.items()
                       if (k.startswith(("TORCHINDUCTOR_", "TORCH_COMPILE")) and "CACHE" not in k) or k in ("CXX", "CC")))


def _module(name: str, state: list) -> None:
    """Stands for a module in a key's pickle (never called: the pickle is hashed, not loaded)."""


class _ConfigPickler(pickle.Pickler):
    """Pickles modules with every tensor by value, except the step's inputs (by shape and dtype)."""

    def __init__(self, file: io.BytesIO, inputs: Iterable[torch.Tensor]) -> None:
        super().__init__(file, protocol=4)
        self._inputs = {id(t) for t in inputs}
        self._storages = {t.untyped_storage().data_ptr() for t in inputs if t.numel()}

    def reducer_override(self, obj):
        if isinstance(obj, torch.nn.Module):  # its settings, buffers and children; not its hooks (the step calls none)
            # nor what its class declares METADATA (e.g. a skill's origin: it describes, it does not compute)
            # (a set in the order of its sorted reprs: its own order depends on the process's string hashes)
            skip = getattr(type(obj), "METADATA", ())
            state = sorted((k, sorted(v, key=repr) if isinstance(v, (set, frozenset)) else v)
                           for k, v in vars(obj).items() if "hook" not in k and k not in skip)
            return _module, (f"{type(obj).__module__}.{type(obj).__qualname__}", state)
        return NotImplemented

    def persistent_id(self, obj):
        if isinstance(obj, torch.Tensor):
            t = obj.detach()
            meta = (tuple(t.shape), str(t.dtype), str(t.device))
            if id(obj) in self._inputs or (t.numel() and t.untyped_storage().data_ptr() in self._storages):
                return ("input",) + meta
            return ("value",) + meta + (hashlib.sha256(t.cpu().contiguous().numpy().tobytes()).hexdigest(),)
        return None


def key(config: tuple, inputs: Iterable[torch.Tensor], args: Iterable[torch.Tensor],
        inductor_configs: dict | None, dynamic_batch: bool = False) -> str | None:
    """The cache key of a build (module docstring): ``config`` is everything the step was made from
    (modules, floats, strings), ``inputs`` the tensors of ``config`` that are inputs of the step, ``args``
    the compiled call's arguments; ``dynamic_batch``: the build takes any size of the arguments' first
    dimension (the key holds the other dimensions only). ``None`` when ``config`` cannot be pickled."""
    inputs, args = list(inputs), list(args)
    buf = io.BytesIO()
    try:
        _ConfigPickler(buf, inputs + args).dump(config)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None
    h = hashlib.sha256()
    for part in _environment() + [source_digest(), repr(sorted((inductor_configs or {}).items()))]:
        h.update(part.encode())
        h.update(b"\0")
    h.update(buf.getvalue())
    for a in args:
        shape = ("*", *a.shape[1:]) if dynamic_batch else tuple(a.shape)
        h.update(f"{shape} {a.dtype} {a.device};".encode())
    return h.hexdigest()[:32]


def entry(k: str) -> Path:
    """The package file of key ``k``."""
    return cache_dir() / f"{k}.pt2"


def store(k: str, package: Path) -> Path:
    """Copy a built ``package`` into the cache under key ``k`` (atomically); returns the entry."""
    dest = entry(k)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    tmp.write_bytes(Path(package).read_bytes())
    os.replace(tmp, dest)
    return dest

