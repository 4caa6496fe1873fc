"""Keyword options of configurable classes (estimators, contact sources): which exist, and a one-line error
for a name that does not (a typo must never run silently with the default)."""
from __future__ import annotations

import inspect

from .errors import ConfigError


def known_options(cls) -> list[str]:
    """The keyword options a class's constructors (along its MRO) accept, besides ``robot``."""
    names = set()
    for c in cls.__mro__:
        init = c.__dict__.get("__init__")
        if init is None:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in ("self", "robot"):
                names.add(p.name)
    return sorted(names)


def reject_unknown_options(what: str, options: dict, cls) -> None:
    """Raise a one-line :class:`ConfigError` naming ``what`` if ``options`` has a key no constructor of ``cls``
    takes (the known ones listed)."""
    unknown = sorted(set(options) - set(known_options(cls)))
    if unknown:
        raise ConfigError(f"{what}: unknown option(s) {', '.join(unknown)} (known: {', '.join(known_options(cls)) or 'none'})")
