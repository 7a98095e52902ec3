"""docs/extending.md and examples/, run as a user would: through the `replay` command, each call a
fresh process (so nothing one command loads is seen by the next, or by the rest of the suite).

The example package is installed by pip into a temporary folder (not into the virtualenv) that
``PYTHONPATH`` puts on the path of every command and of the shared Dask cluster's workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
REPLAY = str(BIN / "replay")
SINGLE = ROOT / "examples" / "single_file"
CTL = "examples/single_file/my_controller.py:make"
METRICS = "examples/single_file/my_metrics.py"
SCENARIO = "examples/single_file/my_scenario.py:scenario"
LOG = "fixtures/reaching/reaching-p01-t001.mcap"


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def lines(text: str) -> list[str]:
    """The lines of a command's stderr, without the progress bar rich draws there."""
    return [ln for ln in text.splitlines() if ln.strip() and "sweep" not in ln]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The example package installed by pip (from a copy: the build leaves files behind) into a
    folder of its own, its entry points visible to any process with it on PYTHONPATH."""
    tmp = tmp_path_factory.mktemp("example-package")
    src = shutil.copytree(ROOT / "examples" / "hrc_replay_example", tmp / "src")
    target = tmp / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation"]
        + ["--no-compile", "--disable-pip-version-check", "--target", str(target), str(src)],
        check=True,
        capture_output=True,
    )
    return target


@pytest.fixture(scope="module")
def env(site) -> dict[str, str]:
    paths = [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]
    out = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(paths),
        "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}",
    }
    out.pop("HRC_REPLAY_PLUGINS", None)
    return out


@pytest.fixture(scope="module")
def scheduler(env) -> str:
    """One local Dask cluster for the module's `--executor dask` calls; its workers are started
    with the example package on their path (a spawned worker takes its parent's ``sys.path``, so
    the package is on ours only while they start)."""
    from replay.batch import local_cluster

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", env["PYTHONPATH"])
        mp.syspath_prepend(env["PYTHONPATH"].split(os.pathsep)[0])
        cluster = local_cluster(2)
    with cluster:
        yield cluster.scheduler_address


@pytest.fixture()
def replay(env):
    """Run `replay ARGS...` from the repository root in a fresh process."""

    def call(*args: str, ok: bool = True):
        proc = subprocess.run([REPLAY, *map(str, args)], cwd=ROOT, env=env, capture_output=True, text=True)
        if ok:
            assert proc.returncode == 0, proc.stderr
        return proc

    return call


def manifest(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "manifest.json").read_text())


# --- the walk-through of docs/extending.md, as written ---------------------------------------------


@pytest.fixture(scope="module")
def walkthrough(env, scheduler, tmp_path_factory) -> dict:
    """Every ```sh block of docs/extending.md from a copy of the repository root (its fixtures and
    examples linked; outputs under out/): a block's lines in order, two blocks at a time (each
    stands on its own); `--executor dask` is given the module's running cluster. Returns the root
    and each command's result, which the tests below check."""
    from concurrent.futures import ThreadPoolExecutor

    root = tmp_path_factory.mktemp("walkthrough")
    for name in ("fixtures", "examples"):
        (root / name).symlink_to(ROOT / name)
    text = (ROOT / "docs" / "extending.md").read_text()
    blocks = re.findall(r"^```sh\n(.*?)^```", text, re.S | re.M)

    def block(text: str) -> dict[str, subprocess.CompletedProcess]:
        done = {}
        for line in (ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")):
            run = line + (f" --scheduler {scheduler}" if "--executor dask" in line else "")
            done[line] = subprocess.run(
                ["bash", "-c", run], cwd=root, env=env, capture_output=True, text=True
            )
        return done

    (root / "out").mkdir()
    with ThreadPoolExecutor(2) as pool:
        results = {k: v for done in pool.map(block, blocks) for k, v in done.items()}
    return {"root": root, "out": root / "out", "results": results}


def test_every_command_of_docs_extending_runs_as_written(walkthrough):
    results = walkthrough["results"]
    assert len(results) >= 15
    for line, proc in results.items():
        assert proc.returncode == 0, f"{line}\n{proc.stdout}\n{proc.stderr}"
    tested = next(p for line, p in results.items() if line.startswith("python -m pytest"))
    assert "3 passed" in tested.stdout  # the skeleton `replay new pipeline` wrote passes its test
    assert (walkthrough["out"] / "cmp-mine" / "report.html").is_file()


def test_the_controller_shown_in_the_docs_is_the_example_file():
    text = (ROOT / "docs" / "extending.md").read_text()
    shown = re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)
    source = (SINGLE / "my_controller.py").read_text()
    assert any(block.startswith("class NearestObject") and block in source for block in shown)


def test_the_single_file_controller_runs_and_its_run_is_viewed(walkthrough):
    run = walkthrough["out"] / "run-mine"
    m = manifest(run)
    assert m["config"]["pipeline"] == "my-controller"
    assert m["config"]["params"] == {"gain": 0.2, "scale": 0.05, "max_speed": 0.3}
    # the spec as written (the file by its name: the same record wherever it lies) and its source
    assert m["plugins"] == [{"spec": "my_controller.py:make", "sha256": sha256(SINGLE / "my_controller.py")}]
    from replay.readers.tabular import read_table

    twist = read_table(run / "outputs.parquet")["command/twist"].values[:, :3]
    speed = (twist**2).sum(axis=1) ** 0.5
    assert 0 < speed.max() <= 0.3 + 1e-12  # the controller's cap
    assert (walkthrough["out"] / "run-mine.rrd").stat().st_size > 10_000


def test_compare_on_dask_gives_the_serial_bytes(walkthrough, env):
    out = walkthrough["out"]
    (line,) = [ln for ln in walkthrough["results"] if "--out out/cmp-mine" in ln]
    serial = line.replace("--executor dask", "--executor serial").replace(
        "out/cmp-mine", "out/cmp-mine-serial"
    )
    proc = subprocess.run(["bash", "-c", serial], cwd=walkthrough["root"], env=env, capture_output=True)
    assert proc.returncode == 0, proc.stderr
    for name in ("metrics.parquet", "runs/results.parquet"):
        assert (out / "cmp-mine" / name).read_bytes() == (out / "cmp-mine-serial" / name).read_bytes(), name
    df = pd.read_parquet(out / "cmp-mine" / "metrics.parquet")
    assert set(df["pipeline"]) == {"my-controller", "nearest-goal"}
    assert set(df["metric"]) == {"goal_accuracy", "time_to_settle", "conflict_fraction"}
    assert len(df) == 4 * 2 * 3


def test_my_metric_by_spec_family_and_environment(walkthrough):
    out = walkthrough["out"]
    by_spec = pd.read_parquet(out / "cmp-metric" / "metrics.parquet")
    assert "mean_command_speed" in set(by_spec["metric"])
    speed = by_spec[by_spec["metric"] == "mean_command_speed"].set_index(["pipeline", "log_id"])["value"]
    assert (speed > 0).all() and (speed <= 0.3 + 1e-9).all()  # both controllers cap at 0.3 m/s
    family = pd.read_parquet(out / "cmp-family" / "metrics.parquet")
    assert set(family["metric"]) == {"goal_accuracy", "final_goal_belief", "mean_command_speed"}
    design = json.loads((out / "cmp-family" / "design.json").read_text())
    assert design["plugins"][0]["spec"] == "my_metrics.py"  # a --plugin file, recorded for `report`
    assert design["plugins"][0]["sha256"] == sha256(SINGLE / "my_metrics.py")
    env = pd.read_parquet(out / "cmp-env" / "metrics.parquet")
    assert list(env["metric"]) == ["final_goal_belief"] and env["value"].notna().all()


def test_the_report_rebuilt_in_a_fresh_process_keeps_a_plugin_metrics_definition(walkthrough):
    md = (walkthrough["out"] / "cmp-family" / "report.md").read_text()  # written by `replay report`
    assert "## mine" in md
    assert "- **mean_command_speed** (m/s, lower is better): Mean norm of the commanded linear velocity" in md
    assert "- **final_goal_belief** (1, higher is better): Mean probability the pipeline gave" in md


def test_a_plugin_metric_keeps_its_definition_when_the_plugin_is_gone(replay, tmp_path):
    metrics = tmp_path / "gone_metrics.py"
    shutil.copy(SINGLE / "my_metrics.py", metrics)
    out = tmp_path / "cmp"
    replay(
        "compare",
        "--logs",
        LOG,
        "--pipelines",
        CTL,
        "--metrics",
        f"{metrics}:mean_command_speed",
        "--out",
        out,
    )
    metrics.unlink()
    (out / "report.md").unlink()
    replay("report", out)
    assert "- **mean_command_speed** (m/s, lower is better): Mean norm" in (out / "report.md").read_text()


def test_my_scenario_synthesises_logs_and_compare_re_simulates_them(walkthrough):
    out = walkthrough["out"]
    logs = sorted(p.name for p in (out / "logs-wide").iterdir())
    assert logs == [f"reaching-wide-p0{p}-t00{t}.mcap" for p in (1, 2) for t in (1, 2)]
    from replay.readers import open_log

    log = open_log(out / "logs-wide" / logs[0])
    assert log.metadata["scenario"] == "reaching-wide"
    assert len(log.metadata["scenario_description"]["objects"]) == 5
    df = pd.read_parquet(out / "cmp-wide" / "metrics.parquet")
    assert set(df["scenario"]) == {"reaching-wide"} and "final_goal_belief" in set(df["metric"])
    assert df.loc[df["metric"] == "final_goal_belief", "value"].notna().all()  # closed loop: `taken`
    results = pd.read_csv(out / "cmp-wide" / "runs" / "results.csv")
    assert set(results["rate_hz"]) == {50.0} and set(results["status"]) == {"ok"}  # the scenario's rate
    design = json.loads((out / "cmp-wide" / "design.json").read_text())
    assert design["scenario"] == "reaching-wide" and design["mode"] == "closed"


def test_my_scenario_fits_its_person_and_hands_a_recording_over_to_the_closed_loop(walkthrough):
    import tomllib

    out = walkthrough["out"]
    fitted = tomllib.loads((out / "partner-wide.toml").read_text())
    assert fitted["scenario"] == "reaching-wide" and sorted(fitted["participant"]) == ["1", "2"]
    assert all(0.5 < p["duration_s"]["value"] < 1.5 for p in fitted["participant"].values())  # s
    run = manifest(out / "run-wide")
    assert run["inputs"]["partner-wide.toml"] == sha256(out / "partner-wide.toml")
    assert run["hand_over"] == {"from_s": 0.6, "partner": "partner-wide.toml"}
    assert run["config"]["rate_hz"] == 50.0  # the scenario's own rate
    from replay.run import load_run

    done = load_run(out / "run-wide", out / "logs-handover" / "reaching-wide-p01-t001.mcap")
    assert [(e.kind, e.t_ns - done.world.start_ns) for e in done.outputs.events if e.kind == "hand_over"] == [
        ("hand_over", 600_000_000)
    ]
    fidelity = json.loads((out / "fidelity-wide.json").read_text())
    assert fidelity["summary"]["reaching-wide"]["logs"] == 6  # re-simulated with `still`, as reaching's
    assert fidelity["summary"]["reaching-wide"]["stream_rms"]["hand/pose (m)"] < 0.05


def test_my_study_file_runs_the_whole_design(walkthrough):
    out = walkthrough["out"] / "cmp-study"
    df = pd.read_parquet(out / "metrics.parquet")
    assert set(df["pipeline"]) == {"my-controller", "nearest-goal"} and set(df["scenario"]) == {
        "reaching-wide"
    }
    assert {"mean_command_speed", "goal_accuracy"} <= set(df["metric"])
    sweep = json.loads((out / "runs" / "sweep.json").read_text())
    params = {j["pipeline"]: dict(j["params"]) for j in sweep["jobs"]}
    assert params["my_controller.py:make"] == {"gain": 0.5} and params["nearest-goal"] == {}
    copied = (walkthrough["out"] / "reaching-baselines.toml").read_text()
    assert 'name = "reaching-baselines"' in copied


def test_the_installed_package_runs_by_its_entry_point_names(walkthrough, replay, site, tmp_path):
    out = walkthrough["out"]
    source = sha256(site / "hrc_replay_example" / "controller.py")
    dist = {"name": "hrc-replay-example", "version": "0.1.0"}
    spec = "hrc_replay_example.controller:make"
    (by_name,) = manifest(out / "run-example")["plugins"]
    assert by_name == {"spec": spec, "sha256": source, "distribution": dist, "entry_point": "example-p"}
    replay("run", LOG, "-p", spec, "-P", "gain=0.2", "--out", tmp_path / "by-spec")
    assert manifest(tmp_path / "by-spec")["plugins"] == [
        {"spec": spec, "sha256": source, "distribution": dist}
    ]
    # the packaged controller is the single file's: the same commands
    from replay.readers.tabular import read_table

    a, b = (read_table(out / d / "outputs.parquet") for d in ("run-example", "run-mine"))
    for stream in ("intent/probs", "command/twist", "command/target_id"):
        assert (a[stream].values == b[stream].values).all(), stream

    df = pd.read_parquet(out / "cmp-example" / "metrics.parquet")
    peak = df[df["metric"] == "example-speed"].groupby("pipeline")["value"].max()
    assert set(peak.index) == {"example-p", "nearest-goal"} and peak["example-p"] < peak["nearest-goal"]
    design = json.loads((out / "cmp-example" / "design.json").read_text())
    assert design["errors"] == [] and design["metric_info"]["example-speed"]["unit"] == "m/s"
    listed = json.loads(replay("pipelines", "--json").stdout)
    assert "example-p" in {p["name"] for p in listed}


# --- provenance and the cache -------------------------------------------------------------------------


def test_a_changed_controller_source_never_reuses_a_cached_result(replay, scheduler, tmp_path):
    """On a running cluster too: a worker that imported the file before imports it again."""
    ctl = tmp_path / "ctl.py"
    shutil.copy(SINGLE / "my_controller.py", ctl)
    out = tmp_path / "cmp"
    args = ["compare", "--logs", LOG, "--pipelines", f"{ctl}:make", "--out", out]
    args += ["--metrics", f"{METRICS}:mean_command_speed", "--executor", "dask", "--scheduler", scheduler]

    def once() -> tuple[float, list[str], set[str]]:
        replay(*args)
        value = float(pd.read_parquet(out / "metrics.parquet")["value"].iloc[0])
        jobs = json.loads((out / "runs" / "sweep.json").read_text())["jobs"]
        shas = {manifest(out / "runs" / j["key"])["plugins"][0]["sha256"] for j in jobs}
        return value, [j["status"] for j in jobs], shas

    first, status, shas = once()
    assert status == ["ok"] and shas == {sha256(ctl)} and first == pytest.approx(0.3)
    assert once()[1] == ["skipped"]  # the same source: the stored result is reused
    ctl.write_text(ctl.read_text().replace("(self.max_speed / speed)", "(0.5 * self.max_speed / speed)"))
    second, status, shas = once()
    assert status == ["ok"] and shas == {sha256(ctl)}  # run again, and the manifest says which source
    assert second == pytest.approx(0.15)
    assert len([d for d in (out / "runs").iterdir() if d.is_dir()]) == 2


# --- errors and bugs -----------------------------------------------------------------------------------

FACTORY_RAISES = """
def check(gain):
    raise RuntimeError(f"gain {gain} is out of range")


def make(gain=1.0):
    return check(gain)
"""


def test_bad_input_is_one_line_and_exit_status_2(replay, tmp_path):
    out = ["--out", str(tmp_path / "x")]
    unknown = replay("run", LOG, "-p", "no-such-pipeline", *out, ok=False).stderr
    assert len(lines(unknown)) == 1 and "unknown pipeline 'no-such-pipeline'; known: " in unknown
    assert "nearest-goal" in unknown  # the known ones, and how to add one:
    assert "my_controller.py:make" in unknown and "hrc_replay.pipelines" in unknown
    assert replay("run", LOG, "-p", "no-such-pipeline", *out, ok=False).returncode == 2
    for spec, problem in (
        ("examples/single_file/missing.py:make", "no such file"),
        ("examples/single_file/my_controller.py:nomake", "has no attribute 'nomake'"),
        ("no_such_package.module:make", "no such module"),
    ):
        res = replay("run", LOG, "-p", spec, *out, ok=False)
        assert res.returncode == 2 and lines(res.stderr) == [lines(res.stderr)[0]], res.stderr
        assert res.stderr.startswith(f"error: {spec}: ")  # the spec as written
        assert problem in res.stderr
    compare = replay("compare", "--logs", LOG, "--pipelines", f"{CTL},nosuch", *out, ok=False)
    assert compare.returncode == 2 and "unknown pipeline 'nosuch'" in compare.stderr
    plugin = ["--plugin", "no_such_plugin_module"]
    for argv in ([*plugin, "run", LOG, "-p", CTL, *out], ["run", LOG, "-p", CTL, *out, *plugin]):
        res = replay(*argv, ok=False)  # anywhere on the line
        assert res.returncode == 2 and lines(res.stderr) == [
            "error: no_such_plugin_module: no such module (is it installed, or on PYTHONPATH?)"
        ]
    param = replay("run", LOG, "-p", CTL, "-P", "gian=2", *out, ok=False)
    assert param.returncode == 2 and "has no parameter 'gian'" in param.stderr and "gain" in param.stderr


def test_a_factory_that_raises_shows_the_plugins_frames_and_exits_1(replay, tmp_path):
    bad = tmp_path / "bad_factory.py"
    bad.write_text(FACTORY_RAISES)
    res = replay("run", LOG, "-p", f"{bad}:make", "--out", tmp_path / "x", ok=False)
    assert res.returncode == 1
    first = f"error: pipeline '{bad}:make' raised RuntimeError: gain 1.0 is out of range"
    assert res.stderr.startswith(first)
    assert f'File "{bad}", line 7, in make' in res.stderr and f'File "{bad}", line 3, in check' in res.stderr
    assert "replay/pipelines" not in res.stderr and "site-packages" not in res.stderr  # ours left out
    debug = replay("--debug", "run", LOG, "-p", f"{bad}:make", "--out", tmp_path / "x", ok=False)
    assert debug.returncode == 1 and "Traceback (most recent call last)" in debug.stderr
    assert "replay/pipelines/registry.py" in debug.stderr and "in check" in debug.stderr  # everything


def test_a_step_that_raises_inside_the_engine_names_the_plugin_and_exits_1(replay, tmp_path):
    bad = tmp_path / "bad_step.py"
    src = (SINGLE / "my_controller.py").read_text()
    bad.write_text(src.replace("        hand = obs.get(", "        hand = 1 / 0 or obs.get(", 1))
    res = replay("run", LOG, "-p", f"{bad}:make", "--out", tmp_path / "x", ok=False)
    assert res.returncode == 1
    assert res.stderr.startswith(f"error: plugin '{bad}' raised ZeroDivisionError: division by zero")
    assert f'File "{bad}"' in res.stderr and "in update" in res.stderr
    assert "replay/engine.py" not in res.stderr
    debug = replay("run", LOG, "-p", f"{bad}:make", "--out", tmp_path / "x", "--debug", ok=False)
    assert debug.returncode == 1 and "replay/engine.py" in debug.stderr


# --- replay new pipeline ------------------------------------------------------------------------------


def test_new_pipeline_writes_a_skeleton_that_passes_its_own_test(replay, env, tmp_path):
    folder = tmp_path / "mine"
    replay("new", "pipeline", "my_planner", "--out", folder)
    module, test = folder / "my_planner.py", folder / "test_my_planner.py"
    assert module.is_file() and test.is_file()
    written = module.read_bytes(), test.read_bytes()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(test)],
        cwd=tmp_path, env=env, capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0 and "3 passed" in proc.stdout, proc.stdout + proc.stderr
    replay("run", LOG, "-p", f"{module}:make", "-P", "gain=0.5", "--out", tmp_path / "run")
    assert manifest(tmp_path / "run")["config"]["pipeline"] == "my-planner"

    again = replay("new", "pipeline", "my_planner", "--out", folder, ok=False)
    assert again.returncode == 2 and lines(again.stderr) == [
        f"error: {module}: already exists; not overwritten (remove it, or pick another NAME or --out)"
    ]
    assert (module.read_bytes(), test.read_bytes()) == written
    module.unlink()  # one of the two is enough to refuse: nothing is written
    assert replay("new", "pipeline", "my_planner", "--out", folder, ok=False).returncode == 2
    assert not module.exists()
    bad = replay("new", "pipeline", "my-planner", "--out", folder, ok=False)
    assert bad.returncode == 2 and "not a name for a pipeline file" in bad.stderr
