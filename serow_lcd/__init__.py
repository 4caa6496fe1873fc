"""serow-lcd: contact-aware floating-base state estimation for humanoids.

``serow_lcd.run(log, ...)`` is what ``serow-lcd run`` calls (:func:`serow_lcd.pipeline.run.run`); the layers,
bottom up: ``geometry``, ``errors``/``results`` <- ``log``, ``robot`` <- ``io`` <- ``contact``, ``estimation``,
``evaluation``, ``sim`` <- ``pipeline`` <- ``cli`` (docs/architecture.md).
"""
from __future__ import annotations

__all__ = ["run"]


def __getattr__(name):
    if name == "run":  # lazily: importing serow_lcd stays cheap
        from .pipeline.run import run

        return run
    raise AttributeError(f"module 'serow_lcd' has no attribute {name!r}")
