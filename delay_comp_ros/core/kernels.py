"""Compiled (numba) cascades: the exact predictor, its commands and batched closed loops.

The kernels (``_cascade_template.py``) are instantiated once per pair of a system's
``step_kernel`` and a controller's ``kappa_kernel``: any system that supplies numba kernels gets
the compiled path. When both kernels are importable by name, the instance is written as a module
under the kernel cache folder (``$DELAY_COMP_KERNEL_CACHE``, default
``~/.cache/delay_comp_ros/kernels``) so that numba caches the compiled code on disk; otherwise it
is compiled in memory for the process (about 3 s).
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

FUTURE_KAPPA = 0
FUTURE_ZERO = 1
_TEMPLATE = Path(__file__).with_name("_cascade_template.py")


def _reference(fn: Any) -> str | None:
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


def _source_of(fn: Any) -> str:
    try:
        return inspect.getsource(getattr(fn, "py_func", fn))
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


def _binding(ref: str, alias: str) -> str:
    module, name = ref.split(":")
    head, _, attr = name.rpartition(".")
    path = f"{module}.{head}" if head else module
    return f"from {path} import {attr} as {alias}  # noqa: E402\n"


def _instantiate(step_fn: Any, kappa_fn: Any) -> ModuleType:
    source = _TEMPLATE.read_text()
    refs = (_reference(step_fn), _reference(kappa_fn))
    # the kernels' own source is part of the name: numba's cache does not track dependencies
    deps = "".join(_source_of(fn) for fn in (step_fn, kappa_fn))
    digest = hashlib.sha1((source + repr(refs) + deps).encode()).hexdigest()[:16]
    name = f"delay_comp_cascade_{digest}"
    if refs[0] is None or refs[1] is None:
        module = ModuleType(name)
        code = compile(source.replace("CACHE = True", "CACHE = False"), name, "exec")
        exec(code, module.__dict__)
        module.__dict__.update(step_fn=step_fn, kappa_fn=kappa_fn)
        return module
    path = kernel_cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(source + "\n" + _binding(refs[0], "step_fn") + _binding(refs[1], "kappa_fn"))
        tmp.replace(path)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's disk cache re-imports the module by name
    spec.loader.exec_module(module)
    return module


class Kernels:
    """The compiled cascade bound to one system's step kernel and one controller's kappa kernel.

    ``cascade``, ``commands``, ``control_step`` and ``closed_loop``: see _cascade_template.py.
    """

    def __init__(self, step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> None:
        module = _instantiate(step_fn, kappa_fn)
        self.cascade: Callable[..., None] = module.cascade
        self.commands: Callable[..., None] = module.commands
        self.control_step: Callable[..., None] = module.control_step
        self.closed_loop: Callable[..., None] = module.closed_loop


def cascade(*args: Any) -> None:
    """``cascade(..., step_fn, kappa_fn)``: the cascade of the pair given last."""
    build(args[-2], args[-1]).cascade(*args[:-2])


@cache
def build(step_fn: Callable[..., None], kappa_fn: Callable[..., None]) -> Kernels:
    """The compiled kernels for one system/controller pair (compiled or loaded on first call)."""
    return Kernels(step_fn, kappa_fn)
