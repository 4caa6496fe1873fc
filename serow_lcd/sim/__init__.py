"""Simulated TALOS logs: MuJoCo world (``world``), walking pattern and whole-body control (``walking``),
scenarios (``scenario``), sensor noise (``sensors``), contact labels (``labels``), the ``simulate`` API
(``api``) and the LCD dataset export (``export``). See ``docs/simulation.md``."""
