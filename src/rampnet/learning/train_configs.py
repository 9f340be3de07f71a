"""The settings of every trainer and their presets: the PINN's (:class:`TrainConfig`), the
identified PINN's (:class:`IdTrainConfig`), KNODE's (:class:`KnodeTrainConfig`) and the GP's
(:class:`GpConfig`), validated on construction (bad values raise ConfigError).

Light on purpose (NumPy and rampnet's ground floor only, no torch, scipy or casadi): the
command line's ``rampnet train KIND --help`` lists these fields, their allowed values, meanings
(each class's ``Attributes:``) and the presets' values without importing a trainer (issue 32).
The trainers (``pinn_train``, ``pinn_id_train``, ``knode_train``, ``gp_fit``) re-export them.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import ClassVar

import numpy as np

from rampnet.errors import (EPOCHS_MAX, HIDDEN_WIDTH_MAX, POINTS_MAX, SEED_MAX,
                            TRAIN_DATA_MIN, ConfigError, check_hidden, check_seed,
                            check_threads)
from rampnet.models.ansatz import ANSATZES, Ansatz
from rampnet.models.defaults import KNODE_WIDTH, NOMINAL_SUBSTEPS
from rampnet.presets import from_preset

#: loss evaluations per L-BFGS line search (one epoch), for every trainer
MAX_EVAL = 25

def _from_fields(cls, d: dict):
    """``cls(**d)``, refusing a key that is none of its fields by name (not a TypeError)."""
    known = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ConfigError(f"{cls.__name__} field", unknown[0], f"one of {', '.join(known)}")
    return cls(**d)


# ------------------------------------------------------------------ PINN
#: the allowed values of the PINN's string fields
PINN_CHOICES: dict[str, tuple[str, ...]] = {
    "mode": ("both", "physics", "data"),
    "optimizer": ("lbfgs", "adam"),
    "noise": ("expected", "epoch", "fixed"),
    "residual_scaling": ("normalised", "none"),
    "dtype": ("float64", "float32"),
    "collocation_method": ("lhs", "sobol"),
    "ansatz": ANSATZES,
    "noise_scale": ("relative", "raw"),
}

PINN_PRESETS: dict[str, dict] = {
    # paper Sec. V-A: 5000 points, |D|/|P| = 1, 4 x 128 tanh, full-batch L-BFGS lr 1, 2000
    # epochs, patience 500 (here 200 and progress >= 0.1 %, P12, P13), sigma = 1 (here: x the
    # remainder scale, its expectation exact: noise = "expected", P4); loss weights 0.01 / 1
    # (paper 1 / 1)
    "paper": dict(n_points=5000, data_ratio=1.0, hidden=(128, 128, 128, 128), optimizer="lbfgs",
                  lr=1.0, max_epochs=2000, patience=200, min_delta=1e-3, sigma=1.0,
                  w_physics=0.01, w_data=1.0, dtype="float32", threads=1),
    # the paper's settings without f_hat (sigma = 0): since noise = "expected" the same
    # weights as "paper" with the nominal ansatz (only the reported physics loss differs);
    # against noise = "epoch" the most accurate and ~5x faster (docs/pinn.md)
    "fast": dict(n_points=5000, data_ratio=1.0, hidden=(128, 128, 128, 128), optimizer="lbfgs",
                 lr=1.0, max_epochs=2000, patience=200, min_delta=1e-3, sigma=0.0,
                 w_physics=0.01, w_data=1.0, dtype="float32", threads=1),
    # one thread, as "paper" and every sweep task: torch's default (all cores) made an epoch
    # ~28x slower on a loaded 2-core box, slower than a paper epoch (docs/pinn.md, log)
    "quick": dict(n_points=1000, data_ratio=1.0, hidden=(64, 64, 64), optimizer="lbfgs",
                  lr=1.0, max_epochs=200, patience=100, min_delta=1e-3, sigma=1.0,
                  w_physics=0.01, w_data=1.0, threads=1, progress=False),
}


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one PINN training run (validated; bad values raise ConfigError).

    Attributes:
        n_points: |P| + |D| used for training (paper 5000).
        data_ratio: |D| / |P| (paper 1; the data-skewness sweep uses 1/16 .. 1).
        mode: "both" (paper), "physics" (no D, ablation) or "data" (no P, ablation).
        hidden: hidden layer widths (paper 4 x 128).
        position_input: feed the position to the network (the paper's literal x0). False
            (default) makes the model translation invariant, as the plant is: measured in
            docs/pinn.md, a position input lets the network tie corrections to where D was
            flown (RAMP-Net lost to nominal 1 m above D's height).
        optimizer: "lbfgs" (full batch, strong Wolfe, paper) or "adam" (full batch, or
            minibatches: ``batch_size``).
        lr: learning rate of the main optimiser (paper 1 for L-BFGS).
        batch_size: rows of P and D together per Adam step (0, default: full batch). Each
            epoch is then one pass over shuffled minibatches, each holding P and D in their
            ratio (:class:`rampnet.learning.loop.Minibatches`, seeded by ``seed``); the
            validation loss and early stopping stay full batch, per epoch. Adam only (the
            main optimiser "adam", or the ``adam_epochs`` warm-up before L-BFGS, which stays
            full batch); >= |P| + |D| is the full batch exactly. For large data (measured
            in docs/performance.md, Minibatch training).
        history_size: L-BFGS memory.
        max_epochs: epochs of the main optimiser (paper 2000).
        patience: early-stopping patience in epochs on the validation loss (paper 500; 200 by
            default: the same best epoch in every training measured, docs/deviations.md P12).
        min_delta: relative gain of the validation loss that counts as progress for
            ``patience`` (:class:`~rampnet.learning.loop.BestWeights`; 0: any gain; the
            weights returned are the best seen either way).
        adam_epochs, adam_lr: optional full-batch Adam warm-up before the main optimiser.
        sigma: std of the additive uncertainty f_hat (paper 1; 0 = ablation), in units of
            ``noise_scale``.
        noise: "expected" (the physics loss's exact expectation over f_hat, see the module
            doc), "epoch" (its Monte-Carlo estimate: one draw, redrawn every epoch) or
            "fixed" (one draw per collocation point for the whole run).
        noise_scale: "relative" (sigma x the std of each component's one-step remainder,
            default) or "raw" (sigma in the ODE's own units). See the module doc.
        ansatz: "nominal" (RK4_t(x0, u) + t^2/T N, default: N = 0 is the nominal model),
            "taylor" (x0 + t f + t^2/T N) or "increment" (x0 + t/T N).
        max_eval: most loss evaluations per L-BFGS epoch (line search included).
        w_physics, w_data: loss weights (paper 1, 1; here 0.01, 1: the physics loss knows
            only the nominal ODE and pulls the learned correction toward zero where the data
            are too; outside D it is the only term; measured in docs/pinn.md).
        residual_scaling: "normalised" (per-component scales, default) or "none" (raw).
        val_fraction: share of D held out for validation (val loss = data loss there;
            physics-only: physics loss without noise on extra held-out collocation points).
        collocation_method: how P is drawn: "lhs" (Latin hypercube) or "sobol".
        collocation_margin: widening of D's ranges for P drawn over D's box (share of each
            range).
        envelope_fraction: share of P drawn over the flight envelope (the rest over D's box);
            1 (default): all of P over the envelope, which contains D's box; 0 = D's box only
            (the first implementation). Dense points in D's box fight the data there.
        envelope_speed, envelope_rate, envelope_tilt: the envelope's bounds (m/s per axis,
            rad/s per axis, rad; None = the largest level-flight tilt), see
            :class:`rampnet.learning.collocation.Envelope`.
        dtype: arithmetic of training; the trained model is float64 either way. The paper
            preset trains in float32 (measured 2.5-4x faster per epoch than float64 and no
            less accurate, docs/pinn.md); the class default stays float64 (small runs).
        threads: torch and BLAS threads during training (:class:`rampnet.blas.limit_threads`;
            None: leave them). One thread per training: a second thread stalls waiting for a
            core on a busy machine (measured in docs/pinn.md, Training and its log); every preset
            sets 1.
        time_budget_s: stop after this wall time (best weights kept); None = no limit.
        seed: seeds the split, the collocation design, f_hat and the initial weights.
        progress: show a tqdm bar with each loss term.
    """

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = PINN_CHOICES
    PRESETS: ClassVar[dict[str, dict]] = PINN_PRESETS

    n_points: int = 5000
    data_ratio: float = 1.0
    mode: str = "both"
    hidden: tuple = (128, 128, 128, 128)
    position_input: bool = False
    optimizer: str = "lbfgs"
    lr: float = 1.0
    batch_size: int = 0
    history_size: int = 100
    max_epochs: int = 2000
    patience: int = 200
    min_delta: float = 0.0
    adam_epochs: int = 0
    adam_lr: float = 1e-3
    sigma: float = 1.0
    noise: str = "expected"
    noise_scale: str = "relative"
    ansatz: Ansatz = Ansatz.NOMINAL
    max_eval: int = MAX_EVAL
    w_physics: float = 0.01
    w_data: float = 1.0
    residual_scaling: str = "normalised"
    val_fraction: float = 0.2
    collocation_method: str = "lhs"
    collocation_margin: float = 0.1
    envelope_fraction: float = 1.0
    envelope_speed: float = 10.0
    envelope_rate: float = 5.0
    envelope_tilt: float | None = None
    dtype: str = "float64"
    threads: int | None = None
    time_budget_s: float | None = None
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        # the ansatz's name (a TOML/JSON/--set string) becomes its value here, once
        object.__setattr__(self, "ansatz", Ansatz.parse(self.ansatz, "TrainConfig.ansatz"))
        for name, allowed in self.CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"TrainConfig.{name}", getattr(self, name),
                                  " or ".join(repr(a) for a in allowed))

        def integer(name, lo, hi=None):
            v = getattr(self, name)
            if (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo
                    or (hi is not None and v > hi)):
                raise ConfigError(f"TrainConfig.{name}", v, f"an integer >= {lo}"
                                  + (f" and <= {hi}" if hi is not None else ""))

        def number(name, lo, hi=math.inf, lo_open=False):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
            if not ok:
                raise ConfigError(f"TrainConfig.{name}", v,
                                  f"a number {'>' if lo_open else '>='} {lo}"
                                  + (f" and <= {hi}" if hi < math.inf else ""))

        # every size bounded before anything is allocated (errors.py: the bounds)
        integer("n_points", 2, POINTS_MAX)
        integer("history_size", 1, 1000)
        integer("max_eval", 1, 1000)
        integer("max_epochs", 0, EPOCHS_MAX)
        integer("patience", 1, EPOCHS_MAX)
        integer("adam_epochs", 0, EPOCHS_MAX)
        integer("batch_size", 0, POINTS_MAX)
        if self.batch_size and self.optimizer != "adam" and not self.adam_epochs:
            raise ConfigError("TrainConfig.batch_size", self.batch_size,
                              "0 (full batch) with optimizer 'lbfgs' and no adam_epochs: "
                              "minibatches are for Adam (optimizer=adam, or an adam_epochs "
                              "warm-up); L-BFGS's line search needs the full batch")
        integer("seed", 0)
        check_seed("TrainConfig.seed", self.seed)
        number("data_ratio", 0, 1e6, lo_open=True)
        number("lr", 0, lo_open=True)
        number("adam_lr", 0, lo_open=True)
        number("sigma", 0)
        number("w_physics", 0)
        number("min_delta", 0, 1)
        number("w_data", 0)
        # 0 held out: no validation loss, every epoch "non-finite" (issue 22)
        number("val_fraction", 0.01, 0.9)
        number("collocation_margin", 0, 10)
        number("envelope_fraction", 0, 1)
        number("envelope_speed", 0, 100, lo_open=True)
        number("envelope_rate", 0, 50, lo_open=True)
        if self.envelope_tilt is not None:
            number("envelope_tilt", 0, math.pi / 2, lo_open=True)
        object.__setattr__(self, "hidden", check_hidden("TrainConfig.hidden", self.hidden))
        check_threads("TrainConfig.threads", self.threads)
        if self.time_budget_s is not None:
            number("time_budget_s", 0, 1e7, lo_open=True)
        # a split that leaves a term without points trains on nothing (non-finite losses)
        if self.mode != "physics" and self.n_data < TRAIN_DATA_MIN:
            raise ConfigError("TrainConfig.data_ratio", self.data_ratio,
                              f"a |D|/|P| that gives |D| >= {TRAIN_DATA_MIN} of n_points = "
                              f"{self.n_points} (it gives {self.n_data})")
        if self.mode != "data" and self.n_colloc < 1:
            raise ConfigError("TrainConfig.data_ratio", self.data_ratio,
                              f"a |D|/|P| that leaves |P| >= 1 of n_points = {self.n_points}"
                              f" (it leaves {self.n_colloc}): <= {self.n_points - 1:g}")
        if self.mode == "both" and (self.w_physics == 0 or self.w_data == 0):
            raise ConfigError("TrainConfig.w_physics/w_data", (self.w_physics, self.w_data),
                              "both > 0 in mode 'both' (use mode 'physics' or 'data')")

    @classmethod
    def preset(cls, name: str, **overrides) -> "TrainConfig":
        """``"paper"`` (Sec. V-A), ``"fast"`` (paper with sigma = 0) or ``"quick"`` (tests/CI),
        with field overrides."""
        return from_preset(cls, cls.PRESETS, name, overrides)

    @classmethod
    def from_budget(cls, name: str, n_points: int | None, data_ratio: float | None, /,
                    **overrides):
        """Preset ``name`` with the paper's budget |P| + |D| = ``n_points`` and |D|/|P| =
        ``data_ratio`` (None: the preset's own); ``overrides`` are applied last."""
        sizes = {k: v for k, v in (("n_points", n_points), ("data_ratio", data_ratio))
                 if v is not None}
        return cls.preset(name, **{**sizes, **overrides})

    @staticmethod
    def all_rows(rows: int, data_ratio: float | None) -> dict:
        """The fields that make |D| every one of ``rows`` training transitions at |D|/|P| =
        ``data_ratio`` (default 1): the fewest |P| + |D| whose |D| = round(n r / (1 + r))
        still holds every row (``rampnet train --budget all``)."""
        r = 1.0 if data_ratio is None else data_ratio
        n = max(2, int(-(-rows * (1.0 + r) // r)))
        while n > 2 and int(round((n - 1) * r / (1.0 + r))) >= rows:
            n -= 1
        return {"n_points": n}

    def to_dict(self) -> dict:
        """The fields as plain values; ``batch_size`` only when set (not 0), so the full-batch
        configs keep the dict, and the sweep key, they had before minibatches existed."""
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["ansatz"] = self.ansatz.value  # the name, as configs and sweep keys store it
        if not d["batch_size"]:
            del d["batch_size"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """The config :meth:`to_dict` wrote (a sweep task's stored value; ConfigError for a
        field it has not)."""
        return _from_fields(cls, {k: (tuple(v) if k == "hidden" else v) for k, v in d.items()})

    def envelope(self):
        """The :class:`~rampnet.learning.collocation.Envelope` of P (None: D's box only)."""
        if self.envelope_fraction == 0:
            return None
        # local: collocation imports scipy, which a config (read by --help) does not need
        from rampnet.learning.collocation import Envelope

        return Envelope(speed=self.envelope_speed, rate=self.envelope_rate,
                        tilt=self.envelope_tilt)

    @property
    def reads_data(self) -> bool:
        """Whether a run reads D beyond its step T: not in mode "physics" with P drawn from
        the flight envelope alone (D's box unused), so such runs are the same on any D."""
        return self.mode != "physics" or self.envelope_fraction < 1

    @property
    def n_data(self) -> int:
        if self.mode == "physics":
            return 0
        if self.mode == "data":
            return self.n_points
        return int(round(self.n_points * self.data_ratio / (1.0 + self.data_ratio)))

    @property
    def n_colloc(self) -> int:
        return 0 if self.mode == "data" else self.n_points - self.n_data


# ------------------------------------------------------------------ identified PINN
#: the PINN's presets (the identification's fields keep their defaults in every preset)
PINN_ID_PRESETS: dict[str, dict] = {name: dict(p) for name, p in PINN_PRESETS.items()}


@dataclass(frozen=True)
class IdTrainConfig(TrainConfig):
    """:class:`~rampnet.learning.pinn_train.TrainConfig` plus the identification's settings.

    Attributes:
        identify: fit theta (False: nominal theta, i.e. the paper RAMP-Net's training).
        id_prior: weight of the ridge toward nominal theta, per parameter in units of its
            range (module doc); 1e-3: moving a parameter across its whole range costs 1e-3
            of a loss that is ~13 (one per state component) at the nominal model.
        id_max_evals: most residual evaluations of the least-squares fit.
        id_substeps: RK4 steps of the fitted base over T (1: the model's own base map).
    """

    PRESETS: ClassVar[dict[str, dict]] = PINN_ID_PRESETS

    identify: bool = True
    id_prior: float = 1e-3
    id_max_evals: int = 100
    id_substeps: int = NOMINAL_SUBSTEPS

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.identify, bool):
            raise ConfigError("IdTrainConfig.identify", self.identify, "true or false")
        v = self.id_prior
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not 0 <= v <= 1e6:
            raise ConfigError("IdTrainConfig.id_prior", v, "a number in [0, 1e6]")
        for name, hi in (("id_max_evals", 10000), ("id_substeps", 100)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
                raise ConfigError(f"IdTrainConfig.{name}", v, f"an integer in [1, {hi}]")

    @classmethod
    def preset(cls, name: str, **overrides) -> "IdTrainConfig":
        """The PINN's presets (``"paper"``, ``"fast"``, ``"quick"``) with field overrides."""
        return from_preset(cls, cls.PRESETS, name, overrides)


# ------------------------------------------------------------------ KNODE
KNODE_PRESETS: dict[str, dict] = {
    # "quick": one torch thread, as the PINN's presets (more threads than free cores stall an
    # epoch); "paper" leaves torch's setting (every sweep task runs with one thread anyway)
    "paper": dict(max_epochs=2000, patience=200, min_delta=1e-3),
    "quick": dict(max_epochs=200, patience=100, min_delta=1e-3, threads=1, progress=False),
}
#: the allowed values of KNODE's string fields
KNODE_CHOICES: dict[str, tuple[str, ...]] = {"optimizer": ("lbfgs", "adam")}


@dataclass(frozen=True)
class KnodeTrainConfig:
    """Settings of one KNODE training run (bad values raise ConfigError); the optimiser and
    stop rule are the PINN's (:class:`TrainConfig`), through the same loop.

    Attributes:
        hidden: width of the residual network's one tanh hidden layer.
        n_data: most training transitions used (the PINN's |D|: 2500 of the paper's 5000).
        optimizer: "lbfgs" (full batch, strong Wolfe, as the PINN) or "adam" (full batch).
        lr: learning rate of the optimiser.
        history_size: L-BFGS memory.
        max_eval: most loss evaluations per L-BFGS epoch (line search included).
        max_epochs: epochs of the optimiser.
        patience: early-stopping patience in epochs on the validation loss.
        min_delta: relative gain of the validation loss that counts as progress for
            ``patience`` (0: any gain).
        val_fraction: share of D held out for validation (the PINN's split for the same
            seed).
        time_budget_s: stop after this wall time (best weights kept); None = no limit.
        threads: torch and BLAS threads during training (None: leave them).
        seed: seeds the split and the initial weights.
        progress: show a tqdm bar with the losses.
    """

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = KNODE_CHOICES
    PRESETS: ClassVar[dict[str, dict]] = KNODE_PRESETS

    hidden: int = KNODE_WIDTH
    n_data: int = 2500
    optimizer: str = "lbfgs"
    lr: float = 1.0
    history_size: int = 100
    max_eval: int = MAX_EVAL
    max_epochs: int = 2000
    patience: int = 200
    min_delta: float = 0.0
    val_fraction: float = 0.2
    time_budget_s: float | None = None
    threads: int | None = None
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        def integer(name, lo, hi):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ConfigError(f"KnodeTrainConfig.{name}", v, f"an integer in [{lo}, {hi}]")

        # every size bounded before anything is allocated (errors.py: the bounds)
        for name, lo, hi in (("hidden", 1, HIDDEN_WIDTH_MAX),
                             ("n_data", TRAIN_DATA_MIN, POINTS_MAX),
                             ("history_size", 1, 1000), ("max_eval", 1, 1000),
                             ("max_epochs", 0, EPOCHS_MAX), ("patience", 1, EPOCHS_MAX)):
            integer(name, lo, hi)
        check_seed("KnodeTrainConfig.seed", self.seed)
        for name, allowed in self.CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(f"KnodeTrainConfig.{name}", getattr(self, name),
                                  " or ".join(repr(a) for a in allowed))
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ConfigError("KnodeTrainConfig.lr", self.lr, "a number > 0")
        if not (0 <= self.min_delta < 1):
            raise ConfigError("KnodeTrainConfig.min_delta", self.min_delta, "a number in [0, 1)")
        # 0 held out: no validation loss, every epoch "non-finite" (issue 22)
        if not (0.01 <= self.val_fraction <= 0.9):
            raise ConfigError("KnodeTrainConfig.val_fraction", self.val_fraction,
                              "a number in [0.01, 0.9]")
        if self.time_budget_s is not None and not (self.time_budget_s > 0):
            raise ConfigError("KnodeTrainConfig.time_budget_s", self.time_budget_s,
                              "None or a time > 0 s")
        check_threads("KnodeTrainConfig.threads", self.threads)

    @classmethod
    def preset(cls, name: str, **overrides) -> "KnodeTrainConfig":
        return from_preset(cls, cls.PRESETS, name, overrides)

    @classmethod
    def from_budget(cls, name: str, n_points: int | None, data_ratio: float | None, /,
                    **overrides) -> "KnodeTrainConfig":
        """Preset ``name`` whose ``n_data`` is the |D| of a PINN budget: |P| + |D| = n_points
        and |D|/|P| = data_ratio (default 1), KNODE seeing only the data (None: the preset's
        own ``n_data``); ``overrides`` (e.g. ``n_data``) are applied last."""
        sized = {}
        if n_points is not None:
            r = 1.0 if data_ratio is None else data_ratio
            sized["n_data"] = int(round(n_points * r / (1.0 + r)))
        return cls.preset(name, **{**sized, **overrides})

    @staticmethod
    def all_rows(rows: int, data_ratio: float | None) -> dict:
        """The fields that make KNODE fit every one of ``rows`` training transitions."""
        return {"n_data": max(1, rows)}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "KnodeTrainConfig":
        """The config :meth:`to_dict` wrote (ConfigError for a field it has not)."""
        return _from_fields(cls, d)


# ------------------------------------------------------------------ GP
GP_PRESETS: dict[str, dict] = {"paper": {}, "quick": {"n_restarts": 0}}


@dataclass(frozen=True)
class GpConfig:
    """Settings of the GP fit (validated): one exact GP per body axis of the residual
    acceleration against the body velocity on that axis, fitted on binned support points.

    Attributes:
        n_points: support points per GP: equal-width bins of the body velocity (an exact GP
            costs n_points^3 per evaluation).
        per_bin: samples nearest each bin's centre averaged into its support point.
        quantile: share of the velocities cut off at each end before binning (outliers).
        n_restarts: restarts of scikit-learn's hyperparameter optimiser.
        val_fraction: share of D held out for the validation residual.
        seed: seeds the split and the optimiser's restarts.
    """

    PRESETS: ClassVar[dict[str, dict]] = GP_PRESETS

    n_points: int = 20
    per_bin: int = 10
    quantile: float = 0.005
    n_restarts: int = 3
    val_fraction: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        # sizes bounded before any fit: n_points support points per GP (exact GP: cubic
        # cost), per_bin samples averaged into each
        for name, lo, hi in (("n_points", 2, 2000), ("per_bin", 1, POINTS_MAX),
                             ("n_restarts", 0, 100), ("seed", 0, SEED_MAX)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ConfigError(f"GpConfig.{name}", v, f"an integer in [{lo}, {hi}]")
        check_seed("GpConfig.seed", self.seed)
        if not (0 <= self.quantile < 0.5):
            raise ConfigError("GpConfig.quantile", self.quantile, "a number in [0, 0.5)")
        if not (0 <= self.val_fraction <= 0.9):
            raise ConfigError("GpConfig.val_fraction", self.val_fraction, "a number in [0, 0.9]")

    @classmethod
    def preset(cls, name: str, **overrides) -> "GpConfig":
        """``"paper"`` (3 restarts) or ``"quick"`` (none), with field overrides."""
        return from_preset(cls, cls.PRESETS, name, overrides)

    @classmethod
    def from_budget(cls, name: str, n_points: int | None, data_ratio: float | None, /,
                    **overrides) -> "GpConfig":
        """Preset ``name`` with ``overrides``: the GP selects its own ~20 support points per
        axis, so the paper's |P| + |D| budget does not apply (and it runs no torch threads
        and no epochs to report)."""
        return cls.preset(name, **{k: v for k, v in overrides.items()
                                   if k not in ("threads", "progress")})

    @staticmethod
    def all_rows(rows: int, data_ratio: float | None) -> dict:
        """None: the GP bins every training row already."""
        return {}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GpConfig":
        """The config :meth:`to_dict` wrote (ConfigError for a field it has not)."""
        return _from_fields(cls, d)



