"""Orchestration, above the maths: read a log, compute contact probabilities, estimate, score, write the
outputs (:mod:`.run`); the streaming driver (:mod:`.stream`); comparisons over logs and settings
(:mod:`.compare`); figures of a comparison (:mod:`.plots`). Nothing below this layer reads or writes files
for a run or knows of another package's job."""
