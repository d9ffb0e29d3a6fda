"""Compiled (numba) cascades: the exact predictor, its commands and batched closed loops.

The kernels are written once, in ``_cascade_kernels.py``, against ``step_fn`` (a system's
``step_kernel``), ``kappa_fn`` (a controller's ``kappa_kernel``) and ``CACHE``, which that
module takes from ``pair_of(__name__)``. numba compiles a kernel's globals in as constants and
caches a kernel on disk only when it is a plain function of a module file (not a closure, not
one taking kernels as arguments), keyed by that file; so ``instantiate`` gives each pair a
module of its own, registered in ``pair_of`` under its name before it runs:

* both kernels importable by name (``_reference``): the text of ``_cascade_kernels.py`` as the
  file ``delay_comp_cascade_<digest>.py`` in the kernel cache folder (``$DELAY_COMP_KERNEL_CACHE``,
  default ``~/.cache/delay_comp_ros/kernels``), ``CACHE`` True: numba caches the compiled code
  beside it. The digest covers the pair's names, that text and the files defining both kernels
  (numba's cache does not track what a kernel calls), so any edit to them makes a new module;
* otherwise: the same text run in memory, ``CACHE`` False, compiled for the process (about 3 s).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

#: how undecided inputs 1..i-1 are filled on window i: along the prediction, or by zero
FUTURE_KAPPA = 0
FUTURE_ZERO = 1
#: the kernels' source, run once per system/controller pair
SOURCE = Path(__file__).with_name("_cascade_kernels.py")
#: the prediction on a delay line (drift_exact.py), run once per pair in the same way
LINE_SOURCE = Path(__file__).with_name("_line_kernels.py")
#: the measurement carry (timing.py), run once per system step kernel (no controller)
CARRY_SOURCE = Path(__file__).with_name("_carry_kernels.py")
#: the files a reference-reading kappa kernel calls into (part of the cache digest)
REFERENCES = Path(__file__).with_name("references.py")
ACTUATE = Path(__file__).with_name("actuator_params.py")
#: module name -> (step kernel, kappa kernel, whether numba caches it, whether kappa takes a
#: parameter array): see pair_of
_PAIRS: dict[str, tuple[Any, Any, bool, bool]] = {}
#: the parameter array passed to 3-argument kappa kernels (unused by them)
NO_PARAMS = np.empty(0)


def pair_of(module: str) -> tuple[Any, Any, bool, bool]:
    """(step_fn, kappa_fn, CACHE, WITH_PARAMS) of the cascade instance named ``module``."""
    try:
        return _PAIRS[module]
    except KeyError:
        raise ImportError(
            f"module: {module!r} not accepted; cascade kernels are made by kernels.build"
        ) from None


def importable_name(fn: Any) -> str | None:
    """``module:qualname`` of a numba kernel if it can be imported by that name, else None."""
    py = getattr(fn, "py_func", fn)
    module, name = getattr(py, "__module__", None), getattr(py, "__qualname__", "")
    if not module or module == "__main__" or "<" in name:
        return None
    try:
        found = importlib.import_module(module)
        for part in name.split("."):
            found = getattr(found, part)
    except (ImportError, AttributeError):
        return None
    return f"{module}:{name}" if found is fn else None


def takes_params(fn: Any) -> bool:
    """True for a kappa kernel of the form kappa(x, t, params, out)."""
    py = getattr(fn, "py_func", fn)
    try:
        return len(inspect.signature(py).parameters) == 4
    except (TypeError, ValueError):
        return False


def params_of(controller: Any) -> Any:
    """The parameter array the compiled kernels pass to the controller's kappa kernel."""
    params = getattr(controller, "kappa_params", None)
    return NO_PARAMS if params is None else params


def _defining_text(fn: Any) -> str:
    """The text of the file defining a kernel (its own source where the file cannot be read)."""
    py = getattr(fn, "py_func", fn)
    try:
        return Path(inspect.getfile(py)).read_text()
    except (OSError, TypeError):
        try:
            return inspect.getsource(py)
        except (OSError, TypeError):
            return repr(fn)


def kernel_cache_dir() -> Path:
    """A writable folder for generated kernel modules."""
    default = Path.home() / ".cache" / "delay_comp_ros"
    base = os.environ.get("DELAY_COMP_KERNEL_CACHE") or str(default)
    for folder in (Path(base) / "kernels", Path(tempfile.gettempdir()) / "delay_comp_ros_kernels"):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if os.access(folder, os.W_OK):
                return folder
        except OSError:
            continue
    raise OSError("no writable folder for compiled kernels; set DELAY_COMP_KERNEL_CACHE")


def module_from_file(name: str, source: str) -> ModuleType:
    """``source`` written once as ``<kernel cache>/<name>.py`` and imported from there."""
    path = kernel_cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(source)
        tmp.replace(path)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's disk cache looks the module up by name
    spec.loader.exec_module(module)
    return module


def _in_memory(name: str, source: str, path: Path) -> ModuleType:
    """``source`` (the text of ``path``) run as module ``name`` without a file (numba cannot
    cache it)."""
    module = ModuleType(name)
    exec(compile(source, str(path), "exec"), module.__dict__)
    return module


def instantiate(step_fn: Any, kappa_fn: Any, template: Path = SOURCE) -> ModuleType:
    """The kernels of ``template`` (``_cascade_kernels.py``, ``_line_kernels.py``, or with
    ``kappa_fn`` None ``_carry_kernels.py``) as a module bound to one pair (see above)."""
    source = template.read_text()
    kind = "cascade" if template == SOURCE else template.stem.strip("_")
    refs = (importable_name(step_fn), "none" if kappa_fn is None else importable_name(kappa_fn))
    cached = refs[0] is not None and refs[1] is not None
    if cached:
        deps = _defining_text(step_fn) + _defining_text(kappa_fn) + REFERENCES.read_text()
        deps += ACTUATE.read_text()
        digest = hashlib.sha1((repr(refs) + source + deps).encode()).hexdigest()[:16]
        name = f"delay_comp_{kind}_{digest}"
    else:
        name = f"delay_comp_{kind}_local_{id(step_fn):x}_{id(kappa_fn):x}"
    _PAIRS[name] = (step_fn, kappa_fn, cached, takes_params(kappa_fn))
    return module_from_file(name, source) if cached else _in_memory(name, source, template)


class Kernels:
    """The compiled cascade bound to one system's step kernel and one controller's kappa kernel.

    ``cascade``, ``commands``, ``control_step`` (``_actuated``, ``_pieces``), ``closed_loop``
    and ``pairs``: see _cascade_kernels.py.
    """

    def __init__(self, step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> None:
        module = instantiate(step_fn, kappa_fn)
        self.cascade: Callable[..., None] = module.cascade
        self.commands: Callable[..., None] = module.commands
        self.control_step: Callable[..., None] = module.control_step
        self.cascade_pieces: Callable[..., None] = module.cascade_pieces
        self.cascade_actuated: Callable[..., None] = module.cascade_actuated
        self.control_step_actuated: Callable[..., None] = module.control_step_actuated
        self.control_step_pieces: Callable[..., None] = module.control_step_pieces
        self.closed_loop: Callable[..., None] = module.closed_loop
        self.pairs: Callable[..., None] = module.pairs
        self.control_batch: Callable[..., None] = module.control_batch


@cache
def build(step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> Kernels:
    """The compiled kernels for one system/controller pair (compiled or loaded on first call)."""
    return Kernels(step_fn, kappa_fn)


@cache
def line_kernel(step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> Callable[..., None]:
    """The compiled prediction on a delay line for one pair (``_line_kernels.on_line``)."""
    kernel: Callable[..., None] = instantiate(step_fn, kappa_fn, LINE_SOURCE).on_line
    return kernel


@cache
def carry_kernel(step_fn: Callable[..., None], name: str = "carry_pieces") -> Callable[..., None]:
    """The compiled measurement carry for one system (``_carry_kernels.carry_pieces``; or
    ``name``, e.g. ``measure_due``: the realised errors of every input in one call)."""
    kernel: Callable[..., None] = getattr(instantiate(step_fn, None, CARRY_SOURCE), name)
    return kernel
