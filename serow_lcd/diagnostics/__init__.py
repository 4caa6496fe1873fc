"""Input checks: what a log and a robot config say about each other, before any estimate
(``serow-lcd check``; ``docs/checks.md``)."""
from .api import check, check_log, preflight
from .report import CheckError, CheckReport, Finding

__all__ = ["CheckError", "CheckReport", "Finding", "check", "check_log", "preflight"]
