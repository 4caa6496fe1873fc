"""Compute back ends of the per-sample hot paths (EKF maths, LCD inference, leg kinematics).

* ``numpy``: the reference implementation, plain numpy (always available);
* ``numba``: the same maths compiled with numba into a few fused kernels on preallocated arrays, checked
  against the reference to 1e-9 in ``tests/unit/test_backends.py``.

The choice: an explicit ``backend=`` argument, else the environment variable ``SEROW_LCD_BACKEND``
(``numpy`` or ``numba``), else ``numba`` when it can be imported. numba is imported only when that
back end is used, so commands that never run a filter do not pay for it.

Compiled kernels are cached on disk (``cache=True``): the first run on a machine compiles them (seconds),
later processes load them (tens of ms). numba writes the cache beside the source (``__pycache__``) and,
when that directory is read-only (an installed wheel in a system site-packages), into the per-user
cache directory (``~/.cache/numba`` style); ``NUMBA_CACHE_DIR`` overrides both.
"""
from __future__ import annotations

import importlib.util
import os

from .errors import ConfigError

BACKENDS = ("numpy", "numba")
ENV_VAR = "SEROW_LCD_BACKEND"


def numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


def resolve_backend(backend: str | None = None) -> str:
    """The back end to use: ``backend`` if given, else ``$SEROW_LCD_BACKEND``, else numba when installed.
    Raises ConfigError on an unknown name or on ``numba`` without numba installed."""
    name = backend if backend is not None else os.environ.get(ENV_VAR) or None
    if name is None:
        return "numba" if numba_available() else "numpy"
    name = str(name).strip().lower()
    if name not in BACKENDS:
        where = "backend" if backend is not None else f"environment variable {ENV_VAR}"
        raise ConfigError(f"{where}: unknown compute back end '{name}' (known: {', '.join(BACKENDS)})")
    if name == "numba" and not numba_available():
        raise ConfigError("compute back end 'numba' asked for, but numba is not installed "
                          "(pip install 'numba==0.68.*', or use backend 'numpy')")
    return name


def njit(fn=None, **kw):
    """``numba.njit`` with the project's defaults (``cache=True``, no fastmath: results must match the
    numpy reference to round-off). Only called from the kernel modules, which import numba themselves."""
    import numba

    opts = {"cache": True, "nogil": True, "error_model": "numpy"}
    opts.update(kw)
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)


def njit_functions(module, names, **kw) -> dict:
    """Compile plain-Python functions of ``module`` (written in the subset numba compiles) as they are, so a
    formula keeps one home: ``{name: compiled}``. Each compiled function sees the compiled versions of the
    others in ``names`` where it calls them by name (e.g. ``right_jacobian`` calling ``skew``)."""
    import types

    g = dict(vars(module))
    out = {}
    for name in names:
        fn = getattr(module, name)
        clone = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
        clone.__qualname__, clone.__module__, clone.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
        out[name] = g[name] = njit(clone, **kw)
    return out
