"""``replay fit-partner``: a scenario's person fitted to trials, checked on synthesised logs whose
true parameters are known; the file is the same bytes twice; a log without what the fit needs is
one line naming it."""

from __future__ import annotations

import tomllib

import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.readers.writers import write_mcap
from replay.scenarios import synthesize_logs
from replay.studies.reaching.scenario import participant_style

runner = CliRunner()
SEED = 4


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fit-logs")
    for log in synthesize_logs("reaching", participants=2, trials=12, seed=SEED):
        write_mcap(log, folder / f"{log.metadata['log_id']}.mcap")
    return folder


def _fit(*args: str) -> str:
    res = runner.invoke(app, ["fit-partner", *args])
    assert res.exit_code == 0, res.output
    return res.output


def test_the_fit_recovers_each_participants_true_style_within_the_stated_errors(trials, tmp_path):
    _fit(str(trials), "--out", str(tmp_path / "partner.toml"))
    fitted = tomllib.loads((tmp_path / "partner.toml").read_text())
    assert fitted["scenario"] == "reaching" and len(fitted["logs"]) == 24
    for p in (1, 2):
        true = participant_style(p, SEED)
        got = fitted["participant"][str(p)]
        assert got["trials"] == 12
        assert abs(got["duration_s"]["value"] - true.duration_s) < 0.001  # s
        assert abs(got["curvature"]["value"] - true.curvature) < 1e-4  # m
        assert abs(got["noise_m"]["value"] / true.noise_m - 1) < 0.02
        change = got["p_change"]
        assert abs(change["value"] - true.p_change) < 2 * max(change["se"], 0.05)
        quality = got["quality"]
        assert quality["heldout_duration_abs_err_s"] < 0.005
        assert quality["heldout_path_rms_m"] < 3 * true.noise_m  # the held-out path is predicted to noise


def test_the_same_trials_give_the_same_bytes(trials, tmp_path):
    _fit(str(trials), "--out", str(tmp_path / "a.toml"))
    _fit(str(trials), "--scenario", "reaching", "--out", str(tmp_path / "b.toml"))
    assert (tmp_path / "a.toml").read_bytes() == (tmp_path / "b.toml").read_bytes()


def test_a_log_without_what_the_fit_needs_is_one_line_naming_it(tmp_path):
    fixture = "fixtures/comanip_short.mcap"
    res = runner.invoke(
        app, ["fit-partner", fixture, "--scenario", "reaching", "--out", str(tmp_path / "x.toml")]
    )
    line = res.output.strip()
    assert res.exit_code == 2 and "\n" not in line
    assert line == f"error: {fixture}: no hand/pose stream (the reaching fit needs the hand's path)"
    assert not (tmp_path / "x.toml").exists()


def test_a_scenario_without_a_fit_says_so(trials, tmp_path):
    task = tmp_path / "my_task.py"
    task.write_text(
        "from replay.scenarios import Scenario\n"
        "from replay.studies.reaching.scenario import synthesize\n"
        "scenario = Scenario('no-fit', 'reaching without a partner fit', synthesize)\n"
    )
    res = runner.invoke(
        app, ["fit-partner", str(trials), "--scenario", f"{task}:scenario", "--out", str(tmp_path / "x.toml")]
    )
    assert res.exit_code == 2 and "scenario 'no-fit' has no partner fit" in res.output
