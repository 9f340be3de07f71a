"""Output paths (issue 22, class 2): an output that names an input never destroys it (same file by
``os.path.samefile``: the same path, another spelling, a symbolic or a hard link), and nothing
inside an output folder is followed out of it (a planted symbolic link is refused, never
written through, and the torn-line repair never truncates a file elsewhere)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from helpers import patch_everywhere, work_started

from rampnet.cli import main
from rampnet.experiments.store import RESULTS_JSONL, ResultStore


@pytest.fixture
def no_work(no_work, monkeypatch):
    """conftest's, and no log CSV read either."""
    import rampnet.learning.dataset as dataset

    patch_everywhere(monkeypatch, dataset, "read_log_csv", work_started)


def _same_file_spellings(tmp_path: Path, src: Path, suffix: str) -> list[Path]:
    """Other names of ``src``: itself, another spelling, a symbolic link, a hard link."""
    sym = tmp_path / f"sym{suffix}"
    sym.symlink_to(src)
    hard = tmp_path / f"hard{suffix}"
    os.link(src, hard)
    return [src, tmp_path / "." / src.name, sym, hard]


@pytest.mark.parametrize("which", range(4))
@pytest.mark.parametrize("kind", ["pinn", "gp"])
def test_train_never_writes_its_dataset(kind, which, tmp_path, no_work, capsys):
    data = tmp_path / "D.npz"
    data.write_bytes(b"the dataset")
    out = _same_file_spellings(tmp_path, data, ".npz")[which]
    assert main(["train", kind, "--data", str(data), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--data" in err and "never replaces an input" in err
    assert data.read_bytes() == b"the dataset"


def test_train_never_writes_its_dataset_as_partial_weights(tmp_path, no_work, capsys):
    data = tmp_path / "M.partial.npz"  # where an interrupted training of M.npz saves
    data.write_bytes(b"the dataset")
    assert main(["train", "pinn", "--data", str(data), "--out", str(tmp_path / "M.npz")]) == 2
    assert "partial" in capsys.readouterr().err


@pytest.mark.parametrize("which", range(4))
def test_import_never_writes_its_log(which, tmp_path, no_work, capsys):
    log = tmp_path / "log.csv"
    log.write_text("t,px\n")
    out = _same_file_spellings(tmp_path, log, ".csv")[which]
    assert main(["import", "--csv", str(log), "--dt", "0.05", "--out", str(out)]) == 2
    assert "--csv" in capsys.readouterr().err
    assert log.read_text() == "t,px\n"


def test_inputs_inside_the_output_folder_are_refused(tmp_path, no_work, capsys):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    overrides = sweep / "config.json"  # the sweep rewrites it
    overrides.write_text("{}")
    assert main(["reproduce", "--overrides", str(overrides), "--out", str(sweep)]) == 2
    assert overrides.read_text() == "{}"
    flight = tmp_path / "fly"
    flight.mkdir()
    model = flight / "flight.npz"
    model.write_bytes(b"model")
    assert main(["fly", "--controller", "ramp-net", "--model", str(model),
                 "--out", str(flight)]) == 2
    assert model.read_bytes() == b"model"
    assert "--out" in capsys.readouterr().err


# ------------------------------------------------------------------ links in output folders
def test_a_planted_results_link_is_never_written_through_or_truncated(tmp_path):
    elsewhere = tmp_path / "precious.txt"
    elsewhere.write_bytes(b"line 1\nlast line without newline")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / RESULTS_JSONL).symlink_to(elsewhere)
    store = ResultStore(sweep)
    with pytest.raises(OSError, match="symbolic link"):
        store.append({"key": "a", "status": "ok", "stop_reason": "completed"})
    assert elsewhere.read_bytes() == b"line 1\nlast line without newline"
    assert not (tmp_path / "precious.txt.torn").exists()


def test_a_planted_torn_file_link_is_not_followed(tmp_path):
    elsewhere = tmp_path / "precious.txt"
    elsewhere.write_bytes(b"keep")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / (RESULTS_JSONL + ".torn")).symlink_to(elsewhere)
    (sweep / RESULTS_JSONL).write_text('{"key": "b", "status": "o')  # a torn tail
    with pytest.raises(OSError, match="symbolic link"):
        ResultStore(sweep).append({"key": "a", "status": "ok", "stop_reason": "completed"})
    assert elsewhere.read_bytes() == b"keep"


@pytest.mark.parametrize("link", [RESULTS_JSONL, "models", "config.json",
                                  "flights/abc/summary.json"])
def test_a_sweep_folder_with_a_link_inside_is_refused(link, tmp_path, monkeypatch, capsys):
    from rampnet.experiments.executors import run_sweep
    from rampnet.experiments.sweep import fly_task

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "f").write_text("keep")
    sweep = tmp_path / "sweep"
    (sweep / link).parent.mkdir(parents=True, exist_ok=True)
    (sweep / link).symlink_to(elsewhere / "f" if "." in link else elsewhere)
    for args in (["reproduce", "--out", str(sweep)],
                 ["reproduce", "--report-only", "--out", str(sweep)]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "symbolic link" in err and "internal error" not in err
    from rampnet.errors import ConfigError

    with pytest.raises(ConfigError, match="symbolic link"):
        run_sweep([fly_task(controller="nominal-mpc", duration=1.0)], sweep, workers=0,
                  progress=False)
    assert sorted(p.name for p in elsewhere.iterdir()) == ["f"]
    assert (elsewhere / "f").read_text() == "keep"


def test_a_flight_folder_with_a_link_inside_is_refused(tmp_path, no_work, capsys):
    elsewhere = tmp_path / "log.npz"
    elsewhere.write_bytes(b"keep")
    out = tmp_path / "fly"
    out.mkdir()
    (out / "flight.npz").symlink_to(elsewhere)
    assert main(["fly", "--out", str(out)]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert elsewhere.read_bytes() == b"keep"


def test_the_output_folder_itself_may_be_a_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "alias").symlink_to(real)
    store = ResultStore(tmp_path / "alias")
    store.append({"key": "a", "status": "ok", "stop_reason": "completed"})
    assert (real / RESULTS_JSONL).is_file()


def test_the_path_checks_work_from_python_and_name_the_value(tmp_path):
    """rampnet.pathcheck, as a library: each refusal names the flag it is given (a
    parameter's name from Python); every spelling of one file is the same file."""
    from rampnet.errors import ConfigError
    from rampnet.pathcheck import check_distinct, check_input, check_output

    src = tmp_path / "in.npz"
    src.write_bytes(b"x" * 10)
    check_input(src, "data")
    with pytest.raises(ConfigError, match="data .*at most 5 bytes"):
        check_input(src, "data", max_bytes=5)
    with pytest.raises(ConfigError, match="data .*regular file"):
        check_input(tmp_path, "data")
    with pytest.raises(ConfigError, match="out .*a file name"):
        check_output(tmp_path, "out", folder=False)
    with pytest.raises(ConfigError, match="out .*whose folders can be made"):
        check_output(src / "under" / "a-file.npz", "out", folder=False)
    check_output(tmp_path / "new" / "D.npz", "out", folder=False)
    for other in _same_file_spellings(tmp_path, src, ".npz"):
        with pytest.raises(ConfigError, match="out .*an output never replaces an input"):
            check_distinct({"data": src}, {"out": other})
    with pytest.raises(ConfigError, match="b .*two outputs"):
        check_distinct({}, {"a": tmp_path / "o.npz", "b": tmp_path / "." / "o.npz"})
    with pytest.raises(ConfigError, match="data .*outside the output folder"):
        check_distinct({"data": src}, {}, {"out": tmp_path})
