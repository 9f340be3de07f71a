"""The report's opening: a verdict on each of the paper's claims, derived from the numbers.

Every experiment section records the claims of the paper it measures through
:meth:`~rampnet.experiments.report_kit.Ctx.claim`: RAMP-Net's advantage over another method
in % (``100 (1 - RAMP-Net / other)`` of a quantity where lower is better; > 0: RAMP-Net is
better, as the paper claims), ours beside the paper's. :func:`judge` applies one stated rule
(:data:`RULE`) to each; nothing here is written by hand about a particular result. Like
:mod:`~rampnet.experiments.catalog.prior` this is a section across experiments: it plans
nothing and is not in :data:`~rampnet.experiments.catalog.MODULES`.

The figure ``paper_vs_ours.png``: (a) every claim, ours against the paper's, with the
identity line and the band of the rule's factor; (b...) every number of ours that has a
published value beside it (:meth:`~rampnet.experiments.report_kit.Ctx.pair`), one panel per
table, with the identity line.
"""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

from rampnet.experiments.report_kit import Ctx, new_figure, save, table
from rampnet.registry import METHODS

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED = (
    "reproduced", "partly", "not reproduced", "not measured")
VERDICTS = (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED)
#: ours within a factor FACTOR of the paper's advantage (same sign) counts as its size
FACTOR = 2.0
#: an advantage below 1/NEGLIGIBLE of the paper's is no effect of the kind claimed
NEGLIGIBLE = 10.0

RULE = (f"Each claim is RAMP-Net's advantage over another method in % (100 (1 - RAMP-Net / "
        "other) of a quantity where lower is better; positive: RAMP-Net better, as the paper "
        "claims), ours (mean over the seeds) beside the paper's. Rule: **reproduced** when "
        f"ours has the paper's sign and lies within a factor {FACTOR:g} of it; **partly** "
        "when it has the paper's sign but not its size (more than a factor "
        f"{FACTOR:g} smaller or larger); **not reproduced** when it has the other sign, or "
        f"is less than 1/{NEGLIGIBLE:g} of the paper's (no effect of the size claimed); **not "
        "measured** when a task behind it did not finish.")

#: why the PID looks so good wherever it appears (docs/deviations.md B5, M1 and "PID against
#: MPC, explained")
PID_REMARK = (
    "**PID is oracle-fed**: its feed-forward uses the reference's exact flatness inputs "
    "(acceleration, body rates, rotor thrusts) and the plant's oracle (true mass, mean drag "
    "with the mean wind, motor efficiencies; docs/deviations.md B5), with stiff tuned gains. "
    "That is why it looks {factor} better than nominal MPC (and can beat Ideal MPC): "
    "nominal MPC predicts with the nominal model (no drag, no efficiencies) under Table I's "
    "soft weights (position 0.5 against 0.1 per N^2 of thrust deviation, docs/deviations.md "
    "M1), which leave a steady tracking offset. Measured (docs/deviations.md, 'PID against "
    "MPC, explained'): without its oracle the PID is 12x worse on the calibrated plant, and "
    "Ideal MPC with 100x the position and velocity weights tracks better than it. The "
    "paper's PID ('tuned', no oracle named) is worse than every MPC; a claim against our PID "
    "compares RAMP-Net with an oracle.")

#: the quantity (Ctx.note, method "pid") under which Fig. 6 records nominal's RMSE over PID's
PID_FACTOR = "Nominal MPC RMSE / PID RMSE"


def pid_remark(factors=()) -> str:
    """:data:`PID_REMARK` with the measured factors (nominal RMSE / PID RMSE) filled in."""
    f = sorted(v for v in factors if math.isfinite(v))
    said = ("several times" if not f else f"{f[0]:.0f}x" if len(f) == 1 or
            round(f[0]) == round(f[-1]) else f"{f[0]:.0f}-{f[-1]:.0f}x")
    return PID_REMARK.format(factor=said)


def judge(ours: float, paper: float, factor: float = FACTOR) -> str:
    """The verdict of one claim (:data:`RULE`): ``ours`` and ``paper`` are RAMP-Net's
    advantage in %; one of :data:`VERDICTS`."""
    if factor < 1:
        raise ValueError(f"factor = {factor!r}: must be >= 1")
    if not (math.isfinite(ours) and math.isfinite(paper)) or paper == 0:
        return NOT_MEASURED
    ratio = ours / paper
    if ratio < 1.0 / NEGLIGIBLE:  # the other sign, zero, or a sliver of the claimed effect
        return NOT_REPRODUCED
    return REPRODUCED if 1.0 / factor <= ratio <= factor else PARTLY


def judged(claims: list[dict]) -> list[dict]:
    """The claims with their ``verdict`` added."""
    return [{**c, "verdict": judge(c["ours"], c["paper"])} for c in claims]


def clearest_negative(claims: list[dict]) -> dict | None:
    """Of the claims not reproduced against a method without an oracle (a claim against
    Ideal MPC or the oracle-fed PID compares RAMP-Net with what no learned model can know),
    the one where the paper claims the largest advantage; None when there is none."""
    neg = [c for c in judged(claims) if c["verdict"] == NOT_REPRODUCED
           and not (c.get("against") in METHODS and METHODS[c["against"]].oracle)]
    return max(neg, key=lambda c: abs(c["paper"])) if neg else None


def _pct(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:+.1f} %"


def section(ctx: Ctx) -> tuple[str, list[Path]]:
    """The verdict table, the counts, the clearest negative result, ``paper_vs_ours.png``;
    also prepended to the headline. Empty when no claim was measured."""
    claims = judged(ctx.claims)
    if not claims:
        return "", []
    regimes = list(dict.fromkeys(c["regime"] for c in claims if c["regime"]))
    by_regime = len(regimes) > 1  # Table III's claims have no regime (flown in none)
    header = ["#", "experiment"] + (["regime"] if by_regime else []) + \
        ["claim of the paper", "ours", "paper", "verdict"]
    rows = []
    for n, c in enumerate(claims, 1):
        v = c["verdict"]
        rows.append([str(n), c["experiment"]] + ([f"`{c['regime']}`" if c["regime"] else "-"]
                                          if by_regime else [])
                    + [c["claim"], _pct(c["ours"]), _pct(c["paper"]),
                       f"**{v}**" if v == NOT_REPRODUCED else v])
    n = Counter(c["verdict"] for c in claims)
    counts = ", ".join(f"{n[v]} {v}" for v in VERDICTS if n[v])
    seeds = len(ctx.cfg.get("seeds", [])) or 1
    text = ["## Verdict: did the paper reproduce?",
            f"{len(claims)} claims of the paper measured ({seeds} seed(s)"
            + (f", plant regimes {', '.join(f'`{r}`' for r in regimes)}" if by_regime else
               f", plant regime `{regimes[0]}`" if regimes else "")
            + f"): **{counts}**.", "", RULE, "", table(header, rows), ""]
    worst = clearest_negative(claims)
    if worst is not None:
        text += ["**Clearest negative result** (of the claims not reproduced against a method "
                 "without an oracle, the one where the paper claims the most): "
                 f"{worst['experiment']}, {worst['claim']}"
                 + (f" (`{worst['regime']}` plant)" if by_regime and worst["regime"] else "")
                 + f": ours {_pct(worst['ours'])} where the paper reports "
                 f"{_pct(worst['paper'])}.", ""]
    if any("PID" in c["claim"] for c in claims):
        text += [pid_remark(v.get("pid", float("nan")) for (_, q), v in ctx.summary.items()
                            if q.startswith(PID_FACTOR)), ""]
    if "ablations" in ctx.cfg.get("experiments", []):
        text += ["The ablations have no verdict: the paper reports no ablation numbers "
                 "(section Ablations gives ours).", ""]
    path = _figure(ctx, claims)
    text += [f"![ours against the paper's]({path.name})", ""]
    ctx.headline[:0] = text[:-2]  # the headline opens with it too (without the figure)
    return "\n".join(text), [path]


COLORS = {REPRODUCED: "tab:green", PARTLY: "tab:orange", NOT_REPRODUCED: "tab:red",
          NOT_MEASURED: "0.6"}


def _identity(ax, lo: float, hi: float, log: bool = False) -> None:
    ax.plot([lo, hi], [lo, hi], color="0.3", lw=0.9, ls="--", label="ours = paper")
    if log:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.grid(True, alpha=0.3, which="both")


#: the claims panel shows advantages in [-CLIP, 100] %; one below is drawn on the lower edge
CLIP = 100.0


def _figure(ctx: Ctx, claims: list[dict]) -> Path:
    groups = list(dict.fromkeys(p["group"] for p in ctx.pairs))
    fig = new_figure(4.6 * (1 + len(groups)), 4.6)
    ax = fig.add_subplot(1, 1 + len(groups), 1)
    lo, hi = -CLIP - 8.0, 108.0
    ax.axhspan(lo, 0.0, color="tab:red", alpha=0.07, zorder=0)  # not reproduced
    ax.fill_between([0, hi], [0, hi / FACTOR], [0, hi * FACTOR], color="tab:green",
                    alpha=0.1, zorder=0, label=f"within x{FACTOR:g} (reproduced)")
    ax.axhline(0, color="0.5", lw=0.7)
    ax.axvline(0, color="0.5", lw=0.7)
    for v in VERDICTS:
        sel = [(n, c) for n, c in enumerate(claims, 1) if c["verdict"] == v
               and math.isfinite(c["ours"]) and math.isfinite(c["paper"])]
        if not sel:
            continue
        ys = [max(c["ours"], -CLIP) for _, c in sel]
        ax.scatter([c["paper"] for _, c in sel], ys, s=30, color=COLORS[v], label=v, zorder=3,
                   edgecolor="k", linewidth=0.4,
                   marker="o")
        for (n, c), y in zip(sel, ys):
            clipped = c["ours"] < -CLIP
            ax.annotate(f"{n}" + (f" ({c['ours']:.0f} %)" if clipped else ""),
                        (c["paper"], y), fontsize=6.5, xytext=(3, 3 if not clipped else 5),
                        textcoords="offset points", color="0.2")
            if clipped:
                ax.scatter([c["paper"]], [y], marker="v", s=30, color=COLORS[v], zorder=4)
    _identity(ax, lo, hi)
    ax.set_xlabel("paper: RAMP-Net's advantage, %")
    ax.set_ylabel("ours: RAMP-Net's advantage, %")
    ax.set_title("(a) the paper's claims (numbers: the verdict table's rows)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    for i, g in enumerate(groups):
        ax = fig.add_subplot(1, 1 + len(groups), i + 2)
        ps = [p for p in ctx.pairs if p["group"] == g]
        vals = [v for p in ps for v in (p["ours"], p["paper"])]
        log = min(vals) > 0 and max(vals) / min(vals) > 20
        lo, hi = min(vals), max(vals)
        pad = 0.05 * (hi - lo) or 1.0
        lo, hi = (lo / 1.5, hi * 1.5) if log else (min(lo - pad, 0.0), hi + pad)
        ax.scatter([p["paper"] for p in ps], [p["ours"] for p in ps], s=22, color="tab:blue",
                   edgecolor="k", linewidth=0.4, zorder=3)
        for p in ps:
            ax.annotate(p["label"], (p["paper"], p["ours"]), fontsize=5.5, xytext=(3, 2),
                        textcoords="offset points", color="0.25")
        _identity(ax, lo, hi, log)
        ax.set_xlabel("paper")
        ax.set_ylabel("ours")
        ax.set_title(f"({chr(ord('b') + i)}) {g}", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.subplots_adjust(wspace=0.3)
    return save(fig, ctx.out / "paper_vs_ours.png")


__all__ = ["FACTOR", "NEGLIGIBLE", "PID_FACTOR", "PID_REMARK", "RULE", "VERDICTS",
           "clearest_negative", "judge", "judged", "pid_remark", "section"]
