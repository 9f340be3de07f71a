"""What every section of ``report.md`` is built with: the context of one section and the
formatting, statistics and figure helpers (``report.py`` and the experiment modules of
:mod:`rampnet.experiments.catalog` import them; this module imports neither).

A number read from a row is NaN unless its task ended normally (:func:`num`); means and stds
skip NaNs; a missing value prints as ``-``. Figures are matplotlib ``Figure`` objects with the
Agg canvas (no pyplot state), written through :func:`rampnet.fileio.atomic_write`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rampnet.experiments.store import ended_normally
from rampnet.experiments.sweep import seed_matters
from rampnet.fileio import atomic_write

__all__ = ["Ctx", "advantage", "drop_empty_sections", "fmt", "heading_level", "mean_std", "new_figure", "num",
           "pm", "ratio_label", "save", "spec_of", "table"]


# ------------------------------------------------------------------ headings
def heading_level(line: str) -> int:
    """The level of a markdown heading line (``## x`` -> 2), 0 for any other line."""
    hashes = len(line) - len(line.lstrip("#"))
    return hashes if 0 < hashes <= 6 and line[hashes:hashes + 1] == " " else 0


def drop_empty_sections(text: str) -> str:
    """Markdown ``text`` without the headings that have nothing under them: a heading is
    kept only when a non-blank line that is not a heading follows it before the next heading
    of its level or above (its subsections count only when they are kept). Fenced code is
    content, never a heading."""
    lines = text.split("\n")
    while True:
        fence, heads = False, []  # (index, level) of every heading outside fences
        for i, line in enumerate(lines):
            if line.lstrip().startswith("```"):
                fence = not fence
            elif not fence and heading_level(line):
                heads.append((i, heading_level(line)))
        empty = set()
        for n, (i, level) in enumerate(heads):
            end = next((j for j, lv in heads[n + 1:] if lv <= level), len(lines))
            if all(not lines[k].strip() for k in range(i + 1, end)):
                empty.add(i)  # a subheading is content until a pass drops it
        if not empty:
            return "\n".join(lines)
        for i in sorted(empty, reverse=True):  # the heading and the blank lines after it
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            del lines[i:j]


# ------------------------------------------------------------------ small helpers
def num(row: dict | None, name: str) -> float:
    """``row[name]`` as a float; NaN for a missing row or value, or a task that did not end
    normally (status not ``ok``, or stopped early)."""
    if not row or row.get("status") != "ok" or not ended_normally(row):
        return float("nan")  # a row whose task did not end normally is never a number
    v = row.get(name)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return v


def mean_std(values) -> tuple[float, float, int]:
    """(mean, sample std, count) of the finite values; (nan, nan, 0) when there are none."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def fmt(value: float, digits: int = 2, sci: bool = False) -> str:
    """``value`` with ``digits`` decimals (``sci``: in e-notation); ``-`` when not finite."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}e}" if sci else f"{value:.{digits}f}"


def pm(values, digits: int = 2, sci: bool = False) -> str:
    """"mean ± std" of the finite values (the mean alone for one; ``-`` for none)."""
    m, s, n = mean_std(values)
    if n == 0:
        return "-"
    if n == 1:
        return fmt(m, digits, sci)
    return f"{fmt(m, digits, sci)} ± {fmt(s, digits, sci)}"


#: what a table without rows says instead (a section never shows an empty table)
NO_ROWS = "none of its tasks has finished (see Task status)"


def table(header: list[str], rows: list[list[str]], empty: str = NO_ROWS) -> str:
    """A markdown table (``|`` in a cell escaped); without ``rows``, one line saying why
    there is none (``empty``), never a header over nothing."""
    if not rows:
        return f"*No rows: {empty}.*"

    def esc(c) -> str:
        return str(c).replace("|", "\\|")

    lines = ["| " + " | ".join(map(esc, header)) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines)


def ratio_label(r: float) -> str:
    """0.0625 -> "1/16", 1.0 -> "1"."""
    if r >= 1:
        return f"{r:g}"
    inv = 1.0 / r
    return f"1/{inv:.0f}" if abs(inv - round(inv)) < 1e-9 else f"{r:g}"


def new_figure(w_in: float, h_in: float):
    """A matplotlib ``Figure`` of ``w_in`` x ``h_in`` inches on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix) atomically; returns ``path``."""
    with atomic_write(path) as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".") or "png", dpi=fig.dpi, bbox_inches="tight")
    return path


def advantage(ramp: float, other: float) -> float:
    """RAMP-Net's advantage over another method in %, for a quantity where lower is better:
    100 (1 - ramp / other); NaN where either is missing or ``other`` is not positive."""
    if not (math.isfinite(ramp) and math.isfinite(other)) or other <= 0:
        return float("nan")
    return 100.0 * (1.0 - ramp / other)


def spec_of(task) -> dict:
    """The ``FlightSpec`` fields of a fly task."""
    return task.params["spec"]


# ------------------------------------------------------------------ a section's context
class Ctx:
    """What a section reads: the plan, the rows, and (``regime``) which plant regime's tasks.

    ``summary[(regime, quantity)][method]`` collects the key numbers of every section for the
    side-by-side table at the top of the report; ``claims`` the paper's claims each section
    measured (:meth:`claim`, judged by :mod:`~rampnet.experiments.catalog.verdict`);
    ``pairs`` every number that has a published value beside it (:meth:`pair`, the "ours
    against the paper's" figure).
    """

    def __init__(self, cfg: dict, plan: dict, rows: dict, out: Path, regime: str | None = None,
                 suffix: str = "", headline: list | None = None,
                 summary: dict | None = None, claims: list | None = None,
                 pairs: list | None = None) -> None:
        self.headline: list[str] = [] if headline is None else headline  # printed by the CLI
        self.summary: dict = {} if summary is None else summary
        self.claims: list[dict] = [] if claims is None else claims
        self.pairs: list[dict] = [] if pairs is None else pairs
        self.cfg, self.plan, self.rows, self.out = cfg, plan, rows, out
        self.regime, self.suffix = regime, suffix

    def for_regime(self, regime: str, suffix: str) -> "Ctx":
        return Ctx(self.cfg, self.plan, self.rows, self.out, regime, suffix, self.headline,
                   self.summary, self.claims, self.pairs)

    def claim(self, experiment: str, claim: str, ours: float, paper: float,
              against: str | None = None) -> None:
        """Record one of the paper's claims as measured here: ``claim`` says who beats whom
        on what; ``ours`` (mean over the seeds) and ``paper`` are RAMP-Net's advantage in %
        (> 0: RAMP-Net is better, as the paper claims) over the controller ``against``
        (None: not a controller, e.g. an integrator)."""
        self.claims.append({"experiment": experiment, "claim": claim, "ours": float(ours),
                            "paper": float(paper), "regime": self.regime,
                            "against": against})

    def pair(self, group: str, label: str, ours: float, paper: float) -> None:
        """Record a number of ours that has a published value (``group``: the table or
        figure, e.g. "Table II"; both in the same unit)."""
        if math.isfinite(ours) and math.isfinite(paper):
            self.pairs.append({"group": group, "label": label, "ours": float(ours),
                               "paper": float(paper), "regime": self.regime})

    def figure(self, name: str) -> Path:
        """Path of figure ``name`` (e.g. "fig4_skewness.png") for this regime."""
        name = Path(name)
        return self.out / f"{name.stem}{self.suffix}{name.suffix}"

    def note(self, quantity: str, method: str, value: float) -> None:
        self.summary.setdefault((self.regime, quantity), {})[method] = value

    def row(self, task) -> dict | None:
        return self.rows.get(task.key)

    def tasks(self, exp: str) -> list:
        """The tasks of ``exp`` in this context's regime (all when no regime is set)."""
        return [t for t in self.plan.get(exp, [])
                if self.regime is None or t.labels.get("regime", self.regime) == self.regime]

    def flights(self, exp: str, role: str | None = None):
        return [t for t in self.tasks(exp) if t.kind == "fly"
                and (role is None or t.labels.get("role") == role)]

    def baseline(self, exp: str, spec: dict) -> dict | None:
        """The Nominal MPC row on the same reference, plant and seed as ``spec`` (a baseline
        whose flight does not depend on its seed, :func:`~rampnet.experiments.sweep.
        seed_matters`, is planned once, with seed 0, for every seed)."""
        for t in self.flights(exp, "baseline"):
            s = spec_of(t)
            if all(s[k] == spec[k] for k in ("trajectory", "radius", "speed",
                                             "disturbances", "height", "duration")) and \
                    (s["seed"] == spec["seed"] or (t.params.get("model") is None
                                                   and "lag_from" not in t.params
                                                   and not seed_matters(s))) and \
                    all(s.get(k) == spec.get(k) for k in ("trajectory_seed",
                                                          "trajectory_params")):
                return self.row(t)
        return None

    def pct_nominal(self, exp: str, task, metric: str = "dtw") -> float:
        v, b = num(self.row(task), metric), num(self.baseline(exp, spec_of(task)), metric)
        if not (math.isfinite(v) and math.isfinite(b)) or b == 0:
            return float("nan")
        return 100.0 * v / b
