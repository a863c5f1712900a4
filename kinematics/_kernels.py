"""The compiled solvers (``_compiled``) as the rest of the package calls them: imported at their first call.

Why not at import: numba, llvmlite and the kernels' machine code cost a process ~150 MB and a second or more;
a process that only builds, pickles and reads poses and geometries (the REST API's, which asks the daemon for
every solve) never needs them. Building a `Geometry` solves its home pose, so a process that builds one has
every kernel loaded before it does anything else, and a control tick never waits for them.

How, at no cost per call: a module names the kernels it calls with `kernels`, which returns stand-ins and
records where they were put. The first stand-in called imports ``_compiled`` (which compiles every kernel, or
loads it from numba's cache) and puts each kernel in place of every stand-in, as the module global its callers
look up anyway: from then on a call is what it was with an eager import. A stand-in given a ``twin`` (a plain
Python function computing the same thing) calls it instead while the kernels are not loaded, so that building
a pose does not load numba.

Also here, because they are part of the kernels' interface and need no numba: `kernel_input` and the status
codes of ``forward_solve``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

import numpy as np

from ._types import FloatArray

__all__ = ["FORWARD_CONVERGED", "FORWARD_DIVERGED", "FORWARD_FAR", "kernel_input", "kernels", "load", "loaded"]

FORWARD_CONVERGED, FORWARD_DIVERGED, FORWARD_FAR = 0, 1, 2

# (module, global) of every stand-in handed out, so that loading can replace each one.
_sites: list[tuple[str, str]] = []
_compiled: ModuleType | None = None


def kernel_input(array: FloatArray) -> FloatArray:
    """``array`` as the kernels' signatures take caller data: C-contiguous and writable (copied if not)."""
    result: FloatArray = np.require(array, requirements=("C_CONTIGUOUS", "WRITEABLE"))
    return result


class _StandIn:
    """Kernel ``name`` until the kernels are loaded: the first call loads them (or calls the twin)."""

    __slots__ = ("_name", "_twin")

    def __init__(self, name: str, twin: Callable[..., Any] | None) -> None:
        self._name = name
        self._twin = twin

    def __call__(self, *args: Any) -> Any:
        if self._twin is not None and _compiled is None:
            return self._twin(*args)
        return getattr(load(), self._name)(*args)

    def __repr__(self) -> str:
        return f"<kernel {self._name}, not loaded yet>"


def kernels(module: str, *names: str, twins: dict[str, Callable[..., Any]] | None = None) -> tuple[Any, ...]:
    """Stand-ins for the kernels ``names``, to be bound as globals of the same names in ``module``.

    Args:
        module: the ``__name__`` of the module whose globals they become (and are replaced in, once loaded).
        names: kernels of ``_compiled``.
        twins: for some of ``names``, a plain Python function with the kernel's signature and results, called
            while the kernels are not loaded.

    Returns:
        One object per name: the kernel itself if the kernels are loaded already, else its stand-in.
    """
    twins = twins or {}
    if _compiled is not None:
        return tuple(getattr(_compiled, name) for name in names)
    _sites.extend((module, name) for name in names)
    return tuple(_StandIn(name, twins.get(name)) for name in names)


def load() -> ModuleType:
    """Import the compiled kernels (once) and put them in place of every stand-in; returns ``_compiled``.

    No lock of our own (kinematics does no threading): the import system runs ``_compiled`` once however many
    threads ask, and putting a kernel in place is idempotent, so two threads loading at once both leave every
    global set to the same kernel; a stand-in still in place meanwhile calls `load` and gets it too. `kernels` runs
    at module import, under the import lock.
    """
    global _compiled
    if _compiled is not None:
        return _compiled
    compiled = importlib.import_module("kinematics._compiled")
    for module, name in list(_sites):
        namespace = sys.modules.get(module)
        if namespace is not None:
            setattr(namespace, name, getattr(compiled, name))
    _compiled = compiled
    return _compiled


def loaded() -> bool:
    """Whether the compiled kernels (and with them numba) are loaded in this process."""
    return _compiled is not None
