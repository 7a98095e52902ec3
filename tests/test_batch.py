"""Sweeps: planning, keys, serial against Dask (byte for byte), failing jobs, resume."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from replay.batch import Job, local_cluster, plan, run_job, run_sweep
from replay.readers.writers import write_mcap
from replay.studies.reaching.scenario import synthesize
from replay.testing.synthetic import comanipulation_like

PIPELINES = ("nearest-goal", "complementary-goal")
FILES = ("results.parquet", "results.csv", "sweep.json")


@pytest.fixture(scope="module")
def scheduler():
    """One two-process local cluster for the module: starting one costs seconds."""
    pytest.importorskip("distributed")
    with local_cluster(2) as cluster:
        yield cluster.scheduler_address


def _logs(root: Path, n: int = 2) -> list[Path]:
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    for p in range(1, n + 1):
        path = root / f"reaching-p{p:02d}.mcap"
        write_mcap(synthesize(p, 1, seed=0), path)
        paths.append(path)
    return paths


@pytest.fixture
def logs(tmp_path) -> list[Path]:
    return _logs(tmp_path / "logs")


def _bytes(out: Path) -> dict[str, bytes]:
    """Every file a sweep wrote, by path relative to its folder."""
    return {str(f.relative_to(out)): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}


def test_plan_is_every_combination_in_a_fixed_order(logs):
    jobs = plan(list(reversed(logs)), list(reversed(PIPELINES)), [3, 1])
    assert len(jobs) == 2 * 2 * 2
    assert [(j.log, j.pipeline, j.seed) for j in jobs] == [
        (str(log), p, s) for log in logs for p in sorted(PIPELINES) for s in (1, 3)
    ]
    assert plan(logs, PIPELINES, [1, 3]) == jobs


def test_key_is_stable_and_follows_bytes_and_seed(logs, tmp_path):
    job = Job(logs[0], "nearest-goal", seed=0, params={"b": 1, "a": 2})
    assert job.params == (("a", 2), ("b", 1)) and hash(job) == hash(
        Job(logs[0], "nearest-goal", params=job.params)
    )
    assert job.key() == job.key() == Job(str(logs[0]), "nearest-goal", params={"a": 2, "b": 1}).key()
    assert Job(logs[0], "nearest-goal", seed=1).key() != Job(logs[0], "nearest-goal", seed=0).key()
    assert Job(logs[0], "complementary-goal").key() != Job(logs[0], "nearest-goal").key()
    # the key follows the file's bytes, not its name
    copy = tmp_path / "copy.mcap"
    shutil.copy(logs[0], copy)
    assert Job(copy, "nearest-goal").key() == Job(logs[0], "nearest-goal").key()
    write_mcap(synthesize(1, 1, seed=5), copy)
    assert Job(copy, "nearest-goal").key() != Job(logs[0], "nearest-goal").key()
    assert Job(tmp_path / "missing.mcap", "nearest-goal").key()  # a missing file still has a key


def test_serial_and_dask_give_the_same_bytes(logs, tmp_path, scheduler):
    jobs = plan(logs, PIPELINES, [0, 1])
    serial = run_sweep(jobs, tmp_path / "serial", progress=False)
    dask = run_sweep(jobs, tmp_path / "dask", executor="dask", scheduler=scheduler, progress=False)
    assert serial.statuses() == dask.statuses() == ["ok"] * len(jobs)
    a, b = _bytes(serial.out_dir), _bytes(dask.out_dir)
    assert set(FILES) <= set(a)
    assert {Path(k).name for k in a} == {*FILES, "outputs.parquet", "manifest.json", "rows.json"}
    assert a.keys() == b.keys()
    for name in a:
        assert a[name] == b[name], name
    # one row per job, in plan order, readable back
    table = pd.read_parquet(serial.out_dir / "results.parquet")
    assert list(table["job"]) == [j.key() for j in jobs]
    assert list(table["seed"]) == [j.seed for j in jobs]
    assert (table["ticks"] > 0).all() and list(table["log_id"].str[:12]) == ["reaching-p01"] * 4 + [
        "reaching-p02"
    ] * 4


def test_a_failing_job_is_an_error_row_and_the_others_finish(logs, tmp_path, scheduler):
    jobs = [
        *plan(logs[:1], PIPELINES, [0]),
        Job(tmp_path / "missing.mcap", "nearest-goal"),
        Job(logs[0], "no-such-pipeline"),
    ]
    serial = run_sweep(jobs, tmp_path / "serial", progress=False)
    dask = run_sweep(jobs, tmp_path / "dask", executor="dask", scheduler=scheduler, progress=False)
    assert serial.statuses() == dask.statuses() == ["ok", "ok", "error", "error"]
    for name in FILES:
        assert (serial.out_dir / name).read_bytes() == (dask.out_dir / name).read_bytes(), name
    table = pd.read_parquet(serial.out_dir / "results.parquet")
    assert list(table["status"]) == ["ok", "ok", "error", "error"]
    assert "no such file" in table["error"][2] and "\n" not in table["error"][2]
    assert table["error"][3].startswith("PluginError: unknown pipeline 'no-such-pipeline'")
    assert table["ticks"][:2].notna().all() and table["ticks"][2:].isna().all()


def test_run_job_never_raises(tmp_path):
    def broken(run):
        raise RuntimeError("metric\nfailed")

    res = run_job(Job(_logs(tmp_path / "logs", 1)[0], "nearest-goal"), tmp_path / "out", evaluate=broken)
    assert (res.status, res.error, res.rows) == ("error", "RuntimeError: metric failed", [])


def test_resume_runs_only_what_is_missing_or_changed(logs, tmp_path, scheduler):
    jobs = plan(logs, PIPELINES, [0, 1])
    out = tmp_path / "out"
    first = run_sweep(jobs, out, progress=False)
    table = (out / "results.parquet").read_bytes(), (out / "results.csv").read_bytes()
    shutil.rmtree(out / jobs[2].key())
    (out / jobs[5].key() / "rows.json").unlink()  # a job interrupted after save_run
    again = run_sweep(jobs, out, executor="dask", scheduler=scheduler, progress=False)
    expected = ["skipped"] * len(jobs)
    expected[2] = expected[5] = "ok"
    assert again.statuses() == expected
    assert ((out / "results.parquet").read_bytes(), (out / "results.csv").read_bytes()) == table
    assert [r.rows for r in again.results] == [r.rows for r in first.results]
    # new bytes in one log: its jobs (and only they) run again, under new keys
    write_mcap(synthesize(1, 1, seed=9), logs[0])
    changed = run_sweep(jobs, out, progress=False)
    assert changed.statuses() == ["ok"] * 4 + ["skipped"] * 4
    assert [r.key for r in changed.results[:4]] != [r.key for r in first.results[:4]]
    assert not run_sweep(jobs, out, resume=False, progress=False).statuses().count("skipped")


def two_rows(run) -> list[dict]:
    """An evaluate with numpy values and two rows per run."""
    n = len(run.outputs["intent/goal"])
    return [{"part": "a", "ticks": np.int64(n), "x": np.float64(np.nan)}, {"part": "b", "ticks": np.int64(n)}]


def test_custom_evaluate_rows_survive_resume(logs, tmp_path):
    jobs = plan(logs, PIPELINES[:1], [0])
    out = tmp_path / "out"
    run_sweep(jobs, out, evaluate=two_rows, progress=False)
    first = (out / "results.parquet").read_bytes()
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["part"]) == ["a", "b", "a", "b"]
    assert list(table.columns[-3:]) == ["part", "ticks", "x"]
    assert run_sweep(jobs, out, evaluate=two_rows, progress=False).statuses() == ["skipped", "skipped"]
    assert (out / "results.parquet").read_bytes() == first


def test_closed_loop_jobs_are_the_same_on_dask_and_need_a_world(logs, tmp_path, scheduler):
    jobs = plan(logs[:2], PIPELINES, [0], rate_hz=100.0, mode="closed")
    serial = run_sweep(jobs, tmp_path / "serial", progress=False)
    dask = run_sweep(jobs, tmp_path / "dask", executor="dask", scheduler=scheduler, progress=False)
    assert serial.statuses() == dask.statuses() == ["ok"] * 4
    a, b = _bytes(serial.out_dir), _bytes(dask.out_dir)
    assert a == b and any(Path(k).name == "world.parquet" for k in a)  # re-simulated worlds saved
    assert Job(logs[0], "nearest-goal", mode="closed").key() != Job(logs[0], "nearest-goal").key()
    other = tmp_path / "other.mcap"
    write_mcap(comanipulation_like(2.0), other)
    (bad,) = run_sweep([Job(other, "nearest-goal", mode="closed")], tmp_path / "bad", progress=False).results
    assert bad.status == "error" and "closed loop needs a log of a scenario with a world" in bad.error
    with pytest.raises(ValueError, match="'open' or 'closed'"):
        Job(logs[0], "nearest-goal", mode="sideways")


def test_a_cluster_of_separate_processes_writes_the_serial_bytes(tmp_path):
    """`dask scheduler` and two `dask worker` commands, as a lab runs them: a sweep and a whole
    `replay compare --scheduler` give the same files as serial ones."""
    from typer.testing import CliRunner

    from replay.cli import app
    from replay.testing.cluster import process_cluster

    logs = _logs(tmp_path / "logs", 3)
    jobs = plan(logs, PIPELINES, [0, 1], vectorised=False)
    serial = run_sweep(jobs, tmp_path / "serial", progress=False)
    runner = CliRunner()
    compare = ["compare", "--logs", str(tmp_path / "logs"), "--pipelines", ",".join(PIPELINES)]
    res = runner.invoke(app, [*compare, "--out", str(tmp_path / "cmp-serial")])
    assert res.exit_code == 0, res.output
    with process_cluster(2) as address:
        dask = run_sweep(jobs, tmp_path / "dask", executor="dask", scheduler=address, progress=False)
        res = runner.invoke(
            app, [*compare, "--executor", "dask", "--scheduler", address, "--out", str(tmp_path / "cmp-dask")]
        )
        assert res.exit_code == 0, res.output
    assert serial.statuses() == dask.statuses() == ["ok"] * len(jobs)
    for name in FILES:
        assert (serial.out_dir / name).read_bytes() == (dask.out_dir / name).read_bytes(), name
    for name in ("metrics.parquet", "metrics.csv"):
        assert (tmp_path / "cmp-serial" / name).read_bytes() == (tmp_path / "cmp-dask" / name).read_bytes()
