"""Repeated warnings said once, with their count: a GP fit's scikit-learn
``ConvergenceWarning`` (a hyperparameter at its bound) comes once per restart and axis, and a
sweep would print dozens; inside :func:`counted_warnings` they are recorded instead, and the
caller says them once (:meth:`WarningCount.line`) and stores the counts (model file, row)."""
from __future__ import annotations

import contextlib
import warnings
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterator


@dataclass
class WarningCount:
    """Warnings seen, by category name (``counts``), with the first message of each."""

    counts: Counter = field(default_factory=Counter)
    examples: dict = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def line(self, what: str) -> str | None:
        """``"gp fit: 12 warnings: 12 x ConvergenceWarning (e.g. '...')"``; None when none."""
        if not self.counts:
            return None
        parts = [f"{n} x {name} (e.g. {self.examples[name][:160]!r})"
                 for name, n in self.counts.most_common()]
        return f"{what}: {self.total} warning(s), said once here: " + "; ".join(parts)

    def to_dict(self) -> dict:
        return dict(self.counts)


@contextlib.contextmanager
def counted_warnings() -> Iterator[WarningCount]:
    """Record (do not print) every warning raised inside, each occurrence counted."""
    seen = WarningCount()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield seen
        finally:
            for w in caught:
                name = w.category.__name__
                seen.counts[name] += 1
                seen.examples.setdefault(name, " ".join(str(w.message).split()))


__all__ = ["WarningCount", "counted_warnings"]
