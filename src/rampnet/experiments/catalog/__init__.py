"""The catalog of the report's experiments: one module per experiment, holding all of it.

:data:`MODULES` (name -> module, in the paper's order) is the one registry of experiments:
:mod:`~rampnet.experiments.paper` plans from it and :mod:`~rampnet.experiments.report` writes
a section per entry. Adding an experiment is a module here and a line in :data:`MODULES`.

Every experiment module offers:

``NAME``
    its name (``--only``, the keys of the plan and of ``config.json``).
``ALIASES``
    other ``--only`` names of the same sweep (``fig6``: ``("table2",)``).
``PER_REGIME``
    True: planned and reported once per plant regime of ``cfg["regimes"]``, on that
    regime's dataset D; False: once (``table3`` has no regime, ``generalization`` its own).
``FULL``, ``QUICK``
    its grid for ``--full`` / ``--quick`` (``cfg[NAME]``; the keys shared by every
    experiment, ``collect``, ``flight``, ``regimes``, ..., are in ``paper.FULL``).
``NOTES``
    its choices where the paper is silent (the report's "Choices of this reproduction").
``plan(cfg, seed, tools)``
    adds its tasks of one seed through ``tools`` (``paper.PlanTools``): ``add(task,
    **labels) -> task`` (the task joins the experiment, labelled), ``model(method, data,
    seed, **opts)`` (a train task), ``fly(method, data, seed, model_task=None, **spec)`` (a
    fly task, the model trained on ``data`` unless given), and for a ``PER_REGIME``
    experiment ``regime`` and ``data`` (that regime's D, already added).
``section(ctx) -> (markdown, [figure paths])``
    its report section, from a :class:`~rampnet.experiments.report_kit.Ctx`.

The published numbers (``PAPER_*``) sit beside the grid of the experiment they belong to.
:mod:`~rampnet.experiments.catalog.prior` is a section across experiments (RAMP-Net against
its nominal prior), not an experiment: it plans nothing and is not in :data:`MODULES`.
"""
from __future__ import annotations

from types import ModuleType

from rampnet.experiments.catalog import (ablations, actuator, adaptation, fig4, fig5, fig6,
                                         generalization, robustness, table3)

#: every experiment, name -> module, in the paper's order (the order of the report), then the
#: experiments beyond the paper: parametric robustness (issue 20), plants that change in flight
#: (issue 21), motors that lag (issue 30)
MODULES: dict[str, ModuleType] = {m.NAME: m for m in (fig4, fig5, fig6, table3, ablations,
                                                      generalization, robustness, adaptation,
                                                      actuator)}

__all__ = ["MODULES"]
