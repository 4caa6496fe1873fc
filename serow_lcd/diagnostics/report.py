"""What ``serow-lcd check`` returns: a :class:`CheckReport` of :class:`Finding` s, and the error it raises."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import LogError
from ..results import Result

INFO, WARNING, ERROR = "info", "warning", "error"
LEVELS = (INFO, WARNING, ERROR)


class CheckError(LogError):
    """A log that failed its input checks (the message names the first failed check; ``serow-lcd check``
    lists them all)."""


@dataclass
class Finding(Result):
    """One measured fact about a log against its robot config.

    ``id``: the check (``streams.rate``, ``imu.mount``... see ``docs/checks.md``); ``level``: info, warning or
    error; ``subject``: the stream role, foot or joint it is about (``base_imu``, ``ft/left``...);
    ``message``: one plain line naming the topic or field and the measured value; ``values``: the measured
    numbers (SI units, in the key names)."""

    id: str
    level: str
    subject: str
    message: str
    values: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"finding level must be one of {LEVELS}, got {self.level!r}")


@dataclass
class CheckReport(Result):
    """The findings of :func:`serow_lcd.diagnostics.check_log` on one log: ``ok`` when no finding is an error."""

    log: str
    robot: str
    duration_s: float
    findings: list = field(default_factory=list)

    def add(self, id: str, level: str, subject: str, message: str, **values) -> Finding:
        f = Finding(id=id, level=level, subject=subject, message=message, values=values)
        self.findings.append(f)
        return f

    def of_level(self, level: str) -> list:
        return [f for f in self.findings if f.level == level]

    @property
    def errors(self) -> list:
        return self.of_level(ERROR)

    @property
    def warnings(self) -> list:
        return self.of_level(WARNING)

    @property
    def ok(self) -> bool:
        return not self.errors

    def find(self, id: str, subject: str | None = None) -> list:
        """The findings of check ``id`` (and ``subject``, when given)."""
        return [f for f in self.findings if f.id == id and (subject is None or f.subject == subject)]

    def failed(self, strict: bool = False) -> list:
        """The findings that fail the log: errors, and warnings too when ``strict``."""
        return [f for f in self.findings if f.level == ERROR or (strict and f.level == WARNING)]

    def counts(self) -> dict:
        return {lv: len(self.of_level(lv)) for lv in LEVELS}

    def headline(self) -> str:
        c = self.counts()
        return (f"{c['error']} error{'s' * (c['error'] != 1)}, {c['warning']} warning{'s' * (c['warning'] != 1)}, "
                f"{c['info']} passed or informational")

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["ok"] = self.ok
        d["counts"] = self.counts()
        return d

    def summary(self) -> str:
        lines = [f"check {self.log} (robot {self.robot}, {self.duration_s:.2f} s): {self.headline()}"]
        order = {ERROR: 0, WARNING: 1, INFO: 2}
        w = max([len(f.id) for f in self.findings] + [2])
        for f in sorted(self.findings, key=lambda f: order[f.level]):
            lines.append(f"  {f.level:<7}  {f.id:<{w}}  {f.message}")
        return "\n".join(lines)
