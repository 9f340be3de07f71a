"""Transition dataset D: recorded ``(x_k, u_k) -> x_{k+1}`` over one step ``dt``.

File format (NPZ, written with ``np.savez``; read with ``allow_pickle=False``):
  * arrays ``x`` (M, 13), ``u`` (M, 4), ``x_next`` (M, 13), float64;
  * ``meta``: a 0-d unicode array holding a JSON string with ``format`` (version),
    ``dt``, ``airframe`` (dict), ``state_layout`` (``"p3,q4wxyz,v3,w3"``), ``sha256`` over the
    three arrays (dtype, shape and bytes of each, in that order) and free-form ``meta``;
  * optional (written since per-flight provenance, absent in older files, which load as one
    flight): array ``flight`` (M,) int64, the flight id of each row, with ``flight_sha256``
    over it, and ``flights`` in the header, one metadata dict per flight id.
Writes are atomic (:func:`rampnet.fileio.atomic_write`). Loading refuses,
with :class:`rampnet.errors.ModelFileError`, a corrupt or truncated file, a checksum
mismatch, another format version or state layout, and (when given) another airframe or dt.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError, ModelFileError, ShapeError
from rampnet.fileio import arrays_sha256, atomic_write, open_regular, read_text
from rampnet.filekind import require_kind
from rampnet.quadrotor.dynamics import NU, NX, STATE_LAYOUT, nominal_ode
from rampnet.quadrotor.params import Airframe, airframe_mismatch
from rampnet.quadrotor.quaternion import rotvec_to_quat

DATASET_FORMAT = "rampnet.dataset/1"
_ARRAYS = ("x", "u", "x_next")


@dataclass
class TransitionDataset:
    """Transitions of the (disturbed) plant sampled at one step ``dt``.

    Attributes:
        x: (M, 13) states x_k.
        u: (M, 4) thrusts u_k held over the step, N.
        x_next: (M, 13) states x_{k+1} after ``dt`` seconds.
        dt: the step in s (= the MPC step T the PINN learns).
        airframe: the airframe that flew.
        meta: free-form JSON-serialisable provenance (plant settings, seed, ...).
        flight: (M,) int64 flight id of each row (default: all 0, one flight), an index into
            ``flights``.
        flights: one JSON-serialisable metadata dict per flight (default: ``[meta]``); kept
            through :meth:`concatenate`, :meth:`split`, :meth:`subset` and :meth:`split_by`.
    """

    x: np.ndarray
    u: np.ndarray
    x_next: np.ndarray
    dt: float
    airframe: Airframe
    meta: dict = field(default_factory=dict)
    flight: np.ndarray | None = None
    flights: list | None = None

    def __post_init__(self) -> None:
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        self.u = np.ascontiguousarray(self.u, dtype=np.float64)
        self.x_next = np.ascontiguousarray(self.x_next, dtype=np.float64)
        m = self.x.shape[0] if self.x.ndim == 2 else -1
        if self.x.ndim != 2 or self.x.shape[1] != NX:
            raise ShapeError("x", self.x.shape, f"(M, {NX})")
        if self.u.shape != (m, NU):
            raise ShapeError("u", self.u.shape, f"({m}, {NU})")
        if self.x_next.shape != (m, NX):
            raise ShapeError("x_next", self.x_next.shape, f"({m}, {NX})")
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError("dt", self.dt, "a finite step > 0 s")
        self.dt = float(self.dt)
        for name in _ARRAYS:
            if not np.isfinite(getattr(self, name)).all():
                raise ConfigError(name, "non-finite values", "finite numbers only")
        if self.flights is None:
            self.flights = [dict(self.meta)]
        if not isinstance(self.flights, list) or not all(isinstance(f, dict)
                                                         for f in self.flights):
            raise ConfigError("flights", type(self.flights).__name__,
                              "a list of one metadata dict per flight")
        flight = np.zeros(m, dtype=np.int64) if self.flight is None else np.asarray(self.flight)
        if flight.shape != (m,):
            raise ShapeError("flight", flight.shape, f"({m},)")
        if m and (not np.issubdtype(flight.dtype, np.integer) or flight.min() < 0
                  or flight.max() >= len(self.flights)):
            raise ConfigError("flight", f"ids {flight.min()}..{flight.max()}",
                              f"integers indexing the {len(self.flights)} flights")
        self.flight = np.ascontiguousarray(flight, dtype=np.int64)

    def __len__(self) -> int:
        return self.x.shape[0]

    def __repr__(self) -> str:
        """One line: transitions, step, flights, airframe, source."""
        name = getattr(self.airframe, "name", type(self.airframe).__name__)
        source = (self.meta or {}).get("source")
        return (f"TransitionDataset({len(self)} transitions over dt = {self.dt:g} s, "
                f"{len(self.flights)} flights, airframe {name}"
                + (f", source {source}" if isinstance(source, str) and len(source) < 40 else "")
                + ")")

    @property
    def sha256(self) -> str:
        return arrays_sha256(self.x, self.u, self.x_next)

    def _take(self, idx: np.ndarray, note: str) -> "TransitionDataset":
        return TransitionDataset(self.x[idx], self.u[idx], self.x_next[idx], self.dt,
                                 self.airframe, {**self.meta, "derived": note},
                                 self.flight[idx], list(self.flights))

    def take(self, idx, note: str) -> "TransitionDataset":
        """The rows ``idx`` (indices, in order) with every flight's metadata; ``note`` says
        why (``meta["derived"]``)."""
        return self._take(np.asarray(idx, dtype=np.int64), note)

    def split_by(self, key: str | None = None, value=None, *, flights=None
                 ) -> tuple["TransitionDataset", "TransitionDataset"]:
        """(rest, held): whole flights held out, those whose metadata ``key`` equals
        ``value`` (compared as strings: ``split_by("condition", "100wind")``, what
        ``rampnet import --holdout condition=100wind`` does) or whose id is in ``flights``.
        A held-out flight never has rows on both sides. ConfigError when nothing or
        everything matches (the split would be empty), naming the values present."""
        if (key is None) == (flights is None):
            raise ConfigError("split_by", f"key={key!r}, flights={flights!r}",
                              "a metadata key (with its value) or flight ids, one of them")
        if flights is not None:
            ids = {int(i) for i in flights}
        else:
            ids = {i for i, f in enumerate(self.flights) if str(f.get(key)) == str(value)}
        held = np.isin(self.flight, sorted(ids))
        if not held.any() or held.all():
            present = sorted({str(f.get(key)) for f in self.flights}) if key else \
                sorted(set(self.flight.tolist()))
            raise ConfigError("holdout", f"{key}={value}" if key else sorted(ids),
                              f"a value that holds out some but not all flights (present: "
                              f"{present})")
        what = f"{key}={value}" if key else f"flights {sorted(ids)}"
        return (self._take(np.flatnonzero(~held), f"split_by rest ({what})"),
                self._take(np.flatnonzero(held), f"split_by held out ({what})"))

    def split(self, fraction: float, seed: int = 0, block: int | None = 20
              ) -> tuple["TransitionDataset", "TransitionDataset"]:
        """Split into (train, val) with about ``round(fraction * M)`` rows in val.

        ``block`` (default 20 transitions = 1 s at T = 0.05 s, the MPC horizon): val is made
        of whole contiguous blocks of one flight (flights are the runs of rows with
        ``x_next[i] == x[i+1]``), drawn at random until the fraction is reached, so the
        consecutive, nearly identical transitions of one stretch of flight never sit on both
        sides (a random row split makes early stopping optimistic). ``block=None``: a random
        split of rows.
        """
        if not (0.0 <= fraction < 1.0):
            raise ConfigError("fraction", fraction, "a number in [0, 1)")
        m = len(self)
        n_val = int(round(fraction * m))
        rng = np.random.default_rng(seed)
        if block is None:
            perm = rng.permutation(m)
            val = np.sort(perm[:n_val])
        else:
            if isinstance(block, bool) or int(block) != block or block < 1:
                raise ConfigError("block", block, "None or an integer >= 1 (transitions)")
            starts = np.flatnonzero(np.concatenate(
                [[True], ~np.all(self.x_next[:-1] == self.x[1:], axis=1)])) if m else []
            ends = np.append(np.asarray(starts[1:], dtype=int), m)
            blocks = [np.arange(a, min(a + int(block), e)) for s0, e in zip(starts, ends)
                      for a in range(s0, e, int(block))]
            chosen, count = [], 0
            for i in rng.permutation(len(blocks)):
                if count >= n_val:
                    break
                chosen.append(blocks[i])
                count += len(blocks[i])
            val = np.sort(np.concatenate(chosen)) if chosen else np.zeros(0, dtype=int)
        train = np.setdiff1d(np.arange(m), val)
        how = "rows" if block is None else f"blocks of {block}"
        return (self._take(train, f"split train seed={seed} ({how})"),
                self._take(val, f"split val seed={seed} ({how})"))

    def subset(self, n: int, seed: int = 0) -> "TransitionDataset":
        """``n`` rows drawn without replacement (all rows, reordered never, if n >= M)."""
        if int(n) != n or n < 0:
            raise ConfigError("n", n, "an integer >= 0")
        if n >= len(self):
            return self
        idx = np.sort(np.random.default_rng(seed).choice(len(self), size=int(n), replace=False))
        return self._take(idx, f"subset n={n} seed={seed}")

    @staticmethod
    def concatenate(parts: list["TransitionDataset"]) -> "TransitionDataset":
        """One dataset of ``parts`` (same dt and airframe), rows in order; each part's flights
        keep their metadata (``flights``) and get ids after the previous parts'."""
        if not parts:
            raise ConfigError("parts", parts, "at least one dataset")
        first = parts[0]
        for p in parts[1:]:
            if p.dt != first.dt or p.airframe != first.airframe:
                raise ConfigError("parts", "mixed dt/airframe", "datasets of one dt and airframe")
        offsets = np.cumsum([0] + [len(p.flights) for p in parts])
        return TransitionDataset(np.concatenate([p.x for p in parts]),
                                 np.concatenate([p.u for p in parts]),
                                 np.concatenate([p.x_next for p in parts]),
                                 first.dt, first.airframe, {"concatenated": len(parts)},
                                 np.concatenate([p.flight + o for p, o in zip(parts, offsets)]),
                                 [f for p in parts for f in p.flights])

    # ------------------------------------------------------------------ from a log
    @classmethod
    def from_log(cls, t, x, u, T: float, airframe: Airframe, *,
                 step_tol: float | None = None, max_gap: float | None = None,
                 meta: dict | None = None) -> "TransitionDataset":
        """Transitions over step ``T`` from one recorded flight (one flight id) at its own rate.

        The log's row i is the state ``x[i]`` at time ``t[i]`` and the thrusts ``u[i]``
        applied from ``t[i]`` until ``t[i+1]`` (a zero-order hold). The model grid is
        ``t[0] + k T``. At each grid time the state is interpolated between the two rows
        around it (position by cubic Hermite with the logged velocity as its derivative,
        velocity and body rates linearly, the quaternion by normalised lerp; a row on the
        grid time is taken as it is), so a log on a drifting or jittered clock resamples onto
        the grid; u_k is the held thrust that covers at least half of the step
        ``[t_k, t_k + T)`` (exactly the controller's command when it ran at 1/T, whatever the
        log's jitter, when the log has >= 2 rows per step), else - the thrusts change inside
        the step - the time-weighted mean of the held thrusts over it (the constant thrust
        with the same impulse). How much the held thrusts change inside a step is recorded
        (``u_spread_within_step_N``: the max over steps of the per-rotor range; thrusts
        changing inside a step are an error of the held-u model that validate warns of).

        Args:
            t: (K,) times, s, strictly increasing.
            x: (K, 13) states [p (world, m), q ([w, x, y, z], body to world, unit),
               v (world, m/s), w (body, rad/s)].
            u: (K, 4) rotor thrusts T0..T3, N, in [0, airframe.max_thrusts].
            T: the model step, s (the MPC step the model learns; 0.05 s in the paper).
            airframe: the airframe that flew (required: a log is read against its vehicle's
                thrust limits; ``rampnet.quadrotor.hummingbird()`` for the paper's).
            step_tol: the clock tolerance, a fraction of the log's median step h (default
                0.02): T must lie within ``step_tol * h`` of a multiple n of h, over the whole
                log and over every stretch of ``max(50, 5 n)`` rows (the clock's drift: a
                0.1 % drift moves T/h by 0.005 at n = 5; a 0.020008 s log fits T = 0.04 s;
                a stretch's step is the mean of its intervals, dropped rows left out).
            max_gap: s, the longest allowed interval between rows (default 2.5 h: one dropped
                row and jitter; interpolation over longer holes is not a measurement).
            meta: provenance merged into the dataset's (and its one flight's) metadata.

        Raises:
            ConfigError / ShapeError naming the rule and the row: shapes, non-finite values,
            time not strictly increasing, a gap longer than ``max_gap``, ``T`` not a multiple
            of the log's step (or the clock drifting off it), a quaternion that is not unit,
            thrusts outside [0, T_max], fewer than two grid points.
        """
        if not isinstance(airframe, Airframe):
            raise ConfigError("airframe", airframe, "the Airframe that flew the log "
                              "(rampnet.quadrotor.hummingbird() for the paper's)")
        if not (isinstance(T, (int, float)) and not isinstance(T, bool) and math.isfinite(T)
                and T > 0):
            raise ConfigError("T", T, "a finite step > 0 s")
        T = float(T)
        t = np.asarray(t, dtype=np.float64)
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        if t.ndim != 1 or t.shape[0] < 2:
            raise ShapeError("t", t.shape, "(K,) with K >= 2 rows")
        k = t.shape[0]
        if x.shape != (k, NX):
            raise ShapeError("x", x.shape, f"({k}, {NX}): one state per time, {STATE_LAYOUT}")
        if u.shape != (k, NU):
            raise ShapeError("u", u.shape, f"({k}, {NU}): rotor thrusts T0..T3 per time")
        for name, arr in (("t", t), ("x", x), ("u", u)):
            bad = ~np.isfinite(arr.reshape(k, -1)).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ConfigError(f"log {name}", f"NaN/inf at row {i} (t = {float(t[i])!r} s)",
                                  "finite values in every row")
        dts = np.diff(t)
        if (dts <= 0).any():
            i = int(np.flatnonzero(dts <= 0)[0])
            raise ConfigError("log t", f"t[{i}] = {float(t[i])!r}, t[{i + 1}] = {float(t[i + 1])!r}",
                              "strictly increasing times")
        step = float(np.median(dts))
        if T < step * (1 - 1e-6):
            raise ConfigError("T", T, f"a step >= the log's step ({step:.6g} s), a multiple "
                                      "of it")
        step_tol = 0.02 if step_tol is None else float(step_tol)
        if not (0 <= step_tol < 0.5):
            raise ConfigError("step_tol", step_tol, "a fraction of the log's step in [0, 0.5)")
        n_mult = max(1, int(round(T / step)))
        off = abs(T / step - n_mult)
        if off > step_tol:
            raise ConfigError("T", T, f"a multiple of the log's step ({step:.6g} s, median): "
                              f"T / step = {T / step:.5g}, {off:.3g} steps off {n_mult} "
                              f"(rule: within step_tol = {step_tol:g} of a step; a jittery "
                              f"clock: raise it with {STEP_TOL_FLAG})")
        window = max(50, 5 * n_mult)
        drift = 0.0
        for a in range(0, max(1, k - 1), window):
            # the stretch's mean step (jitter averages out; dropped rows, > 1.5 steps, left
            # out), not its median, which jitter of a few % of a step moves by ~0.5 %
            part = dts[a:a + window]
            part = part[part < 1.5 * step]
            local = float(part.mean()) if len(part) else step
            dev = abs(T / local - n_mult)
            drift = max(drift, dev)
            if dev > step_tol:
                raise ConfigError("log t: rule 'clock_drift'",
                                  f"the step drifts to {local:.6g} s from row {a} "
                                  f"(t = {t[a]:.6g} s; median {step:.6g} s)",
                                  f"a clock whose local step keeps T = {T:g} s within "
                                  f"step_tol = {step_tol:g} of {n_mult} steps (T / step = "
                                  f"{T / local:.5g} there; a jittery clock: raise it with "
                                  f"{STEP_TOL_FLAG})")
        max_gap = 2.5 * step if max_gap is None else float(max_gap)
        if not (math.isfinite(max_gap) and max_gap > 0):
            raise ConfigError("max_gap", max_gap, "a finite time > 0 s")
        if dts.max() > max_gap + 1e-12:
            i = int(np.argmax(dts > max_gap + 1e-12))
            raise ConfigError("log t", f"a gap of {dts[i]:.6g} s after t = {t[i]:.6g} s "
                              f"(row {i})", f"rows at most max_gap = {max_gap:g} s apart "
                              "(rampnet import --max-gap S allows longer gaps)")
        norms = np.linalg.norm(x[:, 3:7], axis=1)
        if np.abs(norms - 1.0).max() > 1e-3:
            i = int(np.argmax(np.abs(norms - 1.0)))
            raise ConfigError("log x", f"|q| = {norms[i]:.6g} at row {i}",
                              "unit quaternions [w, x, y, z] in columns 3..6 (|q| = 1 +- 1e-3)")
        if (u < 0).any() or (u > airframe.max_thrusts + 1e-9).any():
            i = int(np.flatnonzero(((u < 0) | (u > airframe.max_thrusts + 1e-9)).any(axis=1))[0])
            raise ConfigError("log u", f"{u[i].tolist()} at row {i}",
                              f"rotor thrusts in [0, {airframe.max_thrust:g}] N")
        n = int(math.floor((t[-1] - t[0]) / T + 1e-6 * step / T)) + 1
        if n < 2:
            raise ConfigError("log t", f"{t[-1] - t[0]:g} s long", f"at least one step T = {T:g} s")
        grid = t[0] + T * np.arange(n)
        xs = _resample_states(t, x, grid, 1e-6 * step)
        # the held thrust covering most of each step [g_k, g_k+1)
        ends = np.append(t[1:], np.inf)
        held = np.empty((n - 1, NU))
        spreads = np.empty(n - 1)
        first = np.searchsorted(t, grid, side="right") - 1
        for j in range(n - 1):
            a, b = first[j], max(first[j], np.searchsorted(t, grid[j + 1], side="left") - 1)
            rows = np.arange(a, b + 1)
            cover = np.minimum(ends[rows], grid[j + 1]) - np.maximum(t[rows], grid[j])
            rows = rows[cover > 1e-9 * step]
            cover = cover[cover > 1e-9 * step]
            values, group = np.unique(u[rows], axis=0, return_inverse=True)
            weight = np.bincount(group.reshape(-1), weights=cover)
            best = int(np.argmax(weight))
            held[j] = (values[best] if weight[best] >= 0.5 * cover.sum()
                       else cover @ u[rows] / cover.sum())
            spreads[j] = float(np.ptp(u[rows], axis=0).max())
        info = {**(meta or {}),  # the caller's metadata never replaces what was measured here
                "source": "log", "log_rows": k, "log_step_median_s": step,
                "steps_per_T": n_mult, "step_tol": step_tol, "clock_drift_steps": drift,
                "max_gap_s": max_gap, "u_spread_within_step_N": float(spreads.max()),
                "u_spread_within_step_mean_N": float(spreads.mean())}
        return cls(xs[:-1], held, xs[1:], T, airframe, info)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write ``path`` (.npz) atomically; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "format": DATASET_FORMAT, "dt": self.dt, "airframe": self.airframe.to_dict(),
            "state_layout": STATE_LAYOUT, "n": len(self), "sha256": self.sha256,
            "meta": self.meta, "flights": self.flights,
            "flight_sha256": arrays_sha256(self.flight),
        }
        with atomic_write(path) as fh:
            np.savez(fh, meta=np.array(json.dumps(header)), x=self.x, u=self.u,
                     x_next=self.x_next, flight=self.flight)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, airframe: Airframe | None = None,
             dt: float | None = None) -> "TransitionDataset":
        """Read a file written by :meth:`save`, refusing anything that does not match."""
        path = Path(path)
        require_kind(path, ("zip",), "dataset file", "a rampnet dataset (.npz, from rampnet "
                     "collect or rampnet import)", hints={"csv": "a flight log? rampnet import "
                                                          "--csv FILE --dt T --out D.npz makes "
                                                          "a dataset of it"})
        try:
            with open_regular(path, "dataset file") as fh, \
                    np.load(fh, allow_pickle=False) as data:
                header = json.loads(str(data["meta"][()]))
                arrays = {k: np.array(data[k]) for k in _ARRAYS}
                flight = np.array(data["flight"]) if "flight" in data.files else None
        except FileNotFoundError:
            raise ModelFileError(f"dataset file {path} does not exist") from None
        except Exception as exc:  # zip/CRC/format errors, truncation, bad JSON, missing keys
            raise ModelFileError(f"dataset file {path} is corrupt or not a rampnet dataset "
                                 f"({type(exc).__name__}: {exc})") from None
        if not isinstance(header, dict) or header.get("format") != DATASET_FORMAT:
            raise ModelFileError(f"dataset file {path}: format {header.get('format')!r} is "
                                 f"not supported (expected {DATASET_FORMAT!r})")
        if header.get("state_layout") != STATE_LAYOUT:
            raise ModelFileError(f"dataset file {path}: state layout "
                                 f"{header.get('state_layout')!r}, expected {STATE_LAYOUT!r}")
        digest = arrays_sha256(*(arrays[k] for k in _ARRAYS))
        if digest != header.get("sha256"):
            raise ModelFileError(f"dataset file {path}: checksum mismatch (file damaged?)")
        if flight is not None and arrays_sha256(flight) != header.get("flight_sha256"):
            raise ModelFileError(f"dataset file {path}: flight ids checksum mismatch "
                                 "(file damaged?)")
        if airframe is not None:
            why = airframe_mismatch(airframe, header.get("airframe", {}))
            if why:
                raise ModelFileError(f"dataset file {path} was recorded for another airframe "
                                     f"({why})")
        if dt is not None and float(dt) != float(header.get("dt")):
            raise ModelFileError(f"dataset file {path} has dt = {header.get('dt')} s, "
                                 f"expected {float(dt)} s")
        try:
            frame = airframe or Airframe.from_dict(header["airframe"])
            return cls(arrays["x"], arrays["u"], arrays["x_next"], float(header["dt"]), frame,
                       header.get("meta", {}), flight,
                       header.get("flights") if flight is not None else None)
        except (ConfigError, ShapeError, KeyError, TypeError) as exc:
            raise ModelFileError(f"dataset file {path} is invalid: {exc}") from None


def _resample_states(t: np.ndarray, x: np.ndarray, grid: np.ndarray, snap: float
                     ) -> np.ndarray:
    """States (G, 13) at ``grid`` times (within [t[0], t[-1]]) from log rows ``(t, x)``:
    position by cubic Hermite with the logged velocity as its derivative, velocity and rates
    linearly, the quaternion by normalised lerp (sign-aligned); a grid time within ``snap``
    s of a row takes that row as it is."""
    k = len(t)
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, k - 2)
    h = t[i + 1] - t[i]
    s = np.clip((grid - t[i]) / h, 0.0, 1.0)[:, None]
    x0, x1 = x[i], x[i + 1]
    out = np.empty((len(grid), NX))
    h2 = h[:, None]
    out[:, 0:3] = ((2 * s**3 - 3 * s**2 + 1) * x0[:, 0:3] + (s**3 - 2 * s**2 + s) * h2 * x0[:, 7:10]
                   + (-2 * s**3 + 3 * s**2) * x1[:, 0:3] + (s**3 - s**2) * h2 * x1[:, 7:10])
    out[:, 7:13] = (1 - s) * x0[:, 7:13] + s * x1[:, 7:13]
    q1 = np.where(np.sum(x0[:, 3:7] * x1[:, 3:7], axis=1, keepdims=True) < 0,
                  -x1[:, 3:7], x1[:, 3:7])
    q = (1 - s) * x0[:, 3:7] + s * q1
    out[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    on0 = np.abs(grid - t[i]) <= snap
    on1 = np.abs(t[i + 1] - grid) <= snap
    out[on0] = x0[on0]
    out[on1 & ~on0] = x1[on1 & ~on0]
    return out


# ---------------------------------------------------------------------- synthetic plant
def synthetic_dataset(n: int, dt: float, airframe: Airframe, seed: int = 0,
                      drag: float = 0.3, wind_accel=(0.2, 0.0, 0.0), substeps: int = 10,
                      tilt: float = 0.3, speed: float = 2.0, rate: float = 1.0,
                      thrust_spread: float = 0.3) -> TransitionDataset:
    """Transitions of a simple *disturbed* plant, for tests and benchmarks (not the real sim).

    The plant is the nominal ODE plus a smooth residual acceleration ``-drag * v + wind_accel``
    (linear drag in 1/s and a constant push in m/s^2), integrated by RK4 with ``substeps``
    substeps over ``dt``. States are random hover-ish: position in [-3, 3]^2 x [0.5, 2], a
    random rotation vector of at most ``tilt`` rad per axis (yaw too), velocity in
    [-speed, speed]^3, body rates in [-rate, rate]^3; thrusts are hover thrust times a factor in
    [1 - thrust_spread, 1 + thrust_spread], clipped to [0, T_max].
    """
    from rampnet.integrators import rk4  # ~5 ms of every command's start-up: paid here

    rng = np.random.default_rng(seed)
    x = np.zeros((n, NX))
    x[:, 0:2] = rng.uniform(-3, 3, (n, 2))
    x[:, 2] = rng.uniform(0.5, 2.0, n)
    x[:, 3:7] = rotvec_to_quat(rng.uniform(-tilt, tilt, (n, 3)))
    x[:, 7:10] = rng.uniform(-speed, speed, (n, 3))
    x[:, 10:13] = rng.uniform(-rate, rate, (n, 3))
    u = airframe.hover_thrusts * rng.uniform(1 - thrust_spread, 1 + thrust_spread, (n, 4))
    u = np.clip(u, 0.0, airframe.max_thrusts)
    wind = np.asarray(wind_accel, dtype=np.float64)

    def plant(xx, uu):
        d = nominal_ode(xx, uu, airframe)
        d[..., 7:10] += -drag * xx[..., 7:10] + wind
        return d

    x_next = rk4(plant, x, u, dt, substeps)
    meta = {"plant": "synthetic", "drag": drag, "wind_accel": list(map(float, wind)),
            "seed": seed, "substeps": substeps}
    return TransitionDataset(x, u, x_next, dt, airframe, meta)


# ---------------------------------------------------------------------- CSV flight logs
#: largest CSV read whole, bytes: ~1 h of a 20-column log at 100 Hz is ~100 MB; parsed, a
#: byte of CSV costs ~10 bytes of memory (a 589 MB CSV reached 5.6 GB while parsing)
MAX_CSV_BYTES = 256 << 20
#: most ``#`` comment lines and their bytes in one CSV (metadata is a few lines; 10^6 of them
#: made a 222 MB dataset of 119 transitions)
MAX_COMMENT_LINES = 1000
MAX_COMMENT_BYTES = 64 << 10



def check_comments(lines: list[str], path) -> None:
    """ConfigError for a CSV whose ``#`` comment block is larger than its bounds
    (:data:`MAX_COMMENT_LINES` lines, :data:`MAX_COMMENT_BYTES` bytes)."""
    n = size = 0
    for line in lines:
        if line.lstrip().startswith("#"):
            n += 1
            size += len(line) + 1
            if n > MAX_COMMENT_LINES or size > MAX_COMMENT_BYTES:
                raise ConfigError("--csv", str(path), f"a CSV with at most {MAX_COMMENT_LINES} "
                                  f"comment lines of at most {MAX_COMMENT_BYTES} bytes in all "
                                  "(metadata is a few '# key = value' lines)")


#: columns of a CSV flight log (``rampnet import``): time s; position m (world); quaternion
#: [w, x, y, z] body to world; velocity m/s (world); body rates rad/s; rotor thrusts N
LOG_COLUMNS: tuple[str, ...] = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz",
                                "vx", "vy", "vz", "wx", "wy", "wz", "T0", "T1", "T2", "T3")


def read_log_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (K,), x (K, 13), u (K, 4)) from a CSV flight log with a header of :data:`LOG_COLUMNS`.

    The header names every column of :data:`LOG_COLUMNS` exactly once, in any order, and
    nothing else; then one row per sample, comma-separated numbers. Lines starting with ``#``
    are comments. ConfigError names a missing, unknown or repeated column, or the first line
    that is not numbers.
    """
    path = Path(path)
    try:
        lines = read_text(path, "CSV file", MAX_CSV_BYTES).splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--csv", str(path), f"a readable text file ({exc})") from None
    check_comments(lines, path)
    body = [(i + 1, line) for i, line in enumerate(lines)
            if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise ConfigError("--csv", str(path), "a header line and rows")
    header = [c.strip() for c in body[0][1].split(",")]
    check_columns(header, LOG_COLUMNS, f"exactly the columns {','.join(LOG_COLUMNS)}")
    rows = csv_rows(body, header, LOG_COLUMNS)
    return rows[:, 0], rows[:, 1:1 + NX], rows[:, 1 + NX:]


def check_columns(header: list[str], wanted, allowed: str, shown: int = 8) -> None:
    """ConfigError ("CSV columns", naming what is missing, unknown and repeated, at most
    ``shown`` of each, and how many) unless ``header`` has each of ``wanted`` once and
    nothing else; linear in the header's length (a 10^6-column header is refused at once)."""
    from collections import Counter

    counts = Counter(header)
    groups = (("missing", [c for c in wanted if c not in counts]),
              ("unknown", [c for c in counts if c not in set(wanted)]),
              ("repeated", sorted(c for c, n in counts.items() if n > 1)))
    parts = [f"{label} {cols[:shown]}" + (f" and {len(cols) - shown} more" if len(cols) > shown
                                          else "")
             for label, cols in groups if cols]
    if parts:
        raise ConfigError("CSV columns", f"{'; '.join(parts)} ({len(header)} columns)",
                          allowed)


#: how the clock tolerance is set on the command line (named by the clock refusals)
STEP_TOL_FLAG = "rampnet import --step-tol (the Python API: step_tol=)"


def csv_rows(body: list[tuple[int, str]], header: list[str], columns) -> np.ndarray:
    """(rows, len(columns)) numbers of a CSV's data lines ``body`` ((line number, text), the
    header first) in the order of ``columns`` (names in ``header``); ConfigError names the
    first line with another count of values or a value that is not a number."""
    order = [header.index(c) for c in columns]
    rows = np.empty((len(body) - 1, len(order)))
    for r, (lineno, line) in enumerate(body[1:]):
        cells = line.split(",")
        if len(cells) != len(header):
            raise ConfigError(f"CSV line {lineno}", line[:80],
                              f"{len(header)} comma-separated values")
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise ConfigError(f"CSV line {lineno}", line[:80], "numbers only") from None
        rows[r] = [values[j] for j in order]
    return rows


def write_log_csv(path: str | os.PathLike, t, x, u) -> Path:
    """Write a CSV flight log in the :data:`LOG_COLUMNS` layout (the inverse of read_log_csv)."""
    path = Path(path)
    data = np.column_stack([np.asarray(t, dtype=np.float64), np.asarray(x, dtype=np.float64),
                            np.asarray(u, dtype=np.float64)])
    with atomic_write(path) as fh:
        fh.write((",".join(LOG_COLUMNS) + "\n").encode())
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    return path
