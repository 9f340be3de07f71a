"""``rampnet evaluate``: held-out open-loop errors of model files against the nominal model.

:func:`evaluate_files` loads a dataset and model files of any learned kind (checked against
the dataset's airframe and step T), takes the dataset through the rotor lag a model was
trained behind (``header["training"]["actuator"]``) for that model, and runs
:func:`rampnet.learning.evaluate.evaluate_models`; :func:`write_outputs` writes
``evaluate.json`` (strict JSON) and ``evaluate.png`` (RMSE against horizon per group).
"""
from __future__ import annotations

import json
from pathlib import Path

from rampnet.errors import ConfigError, same_step
from rampnet.learning.evaluate import NOMINAL, UNITS, Evaluation, evaluate_models
from rampnet.quadrotor.params import Airframe, airframe_differences
from rampnet.safefile import header_of
from rampnet.learning.dataset import TransitionDataset
from rampnet.registry import load_model, motor_time_constant_of
from rampnet.fileio import atomic_write


def model_names(paths: list[Path]) -> list[str]:
    """One distinct name per model file: its stem, with its folder where two stems agree."""
    stems = [Path(p).stem for p in paths]
    names = [s if stems.count(s) == 1 else f"{Path(p).parent.name}/{s}"
             for s, p in zip(stems, paths)]
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n} ({seen[n]})")
    return [n if n != NOMINAL else f"{n} (file)" for n in out]


def check_model_against(model_file: Path, data, data_path) -> None:
    """Refuse a model file made for another airframe or step T than the dataset's, naming
    what differs (before loading it)."""
    header = header_of(model_file)
    try:
        recorded, T = Airframe.from_dict(header["airframe"]), float(header["T"])
    except Exception:  # noqa: BLE001 - a damaged header: loading the file says why
        return
    diffs = airframe_differences(recorded, data.airframe)
    if diffs:
        raise ConfigError("--model", str(model_file), f"a model of the dataset's airframe "
                          f"{data.airframe.name!r} ({data_path}); it was trained for "
                          f"{recorded.name!r}, which differs in " + "; ".join(diffs))
    if not same_step(T, data.dt):
        raise ConfigError("--model", str(model_file), f"a model of the dataset's step T = "
                          f"{data.dt:g} s ({data_path}); it predicts over T = {T:g} s")


def evaluate_files(data_path, model_paths, horizon_s: float = 0.5, by: str | None = None
                   ) -> tuple[Evaluation, dict[str, str]]:
    """(:class:`Evaluation`, ``{name: kind}``) of model files on dataset ``data_path``."""
    data = TransitionDataset.load(data_path)
    paths = [Path(p) for p in model_paths]
    models, kinds, lags = {}, {}, {}
    for name, path in zip(model_names(paths), paths):
        check_model_against(path, data, data_path)
        kinds[name], models[name] = load_model(path, data.airframe, data.dt)
        tau = motor_time_constant_of(path)
        if tau > 0:
            lags[name] = tau
    return evaluate_models(data, models, horizon_s, by=by, lags=lags), kinds


def write_outputs(ev: Evaluation, out: Path, kinds: dict | None = None,
                  source: dict | None = None) -> tuple[Path, Path]:
    """``out/evaluate.json`` and ``out/evaluate.png``, written atomically."""
    # matplotlib: ~0.5 s, paid only to draw
    from rampnet.plots import plot_horizon_errors

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {**ev.to_dict(), "kinds": dict(kinds or {}), **({"source": source} if source else {})}
    js = out / "evaluate.json"
    with atomic_write(js, "w") as fh:
        fh.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    png = plot_horizon_errors(ev.horizons_s, {m: ev.overall[m].rmse for m in ev.models}, UNITS,
                              out / "evaluate.png",
                              title=f"open-loop RMSE against horizon ({ev.n_windows} windows "
                                    f"of {ev.horizon_steps} steps, T = {ev.dt:g} s)")
    return js, png


__all__ = ["model_names", "check_model_against", "evaluate_files", "write_outputs"]
