"""The registry mechanism (replay.plugins): specs, entry points, plugin modules, provenance, blame."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from replay import plugins
from replay.batch import Job, plan, run_sweep
from replay.pipelines import make_pipeline, pipelines
from replay.plugins import PluginError, PluginFailure, Registry, load_spec

CONTROLLER = '''
"""A plugin file: a pipeline that heads for the nearest object, at a gain."""
import numpy as np
from replay.pipelines import Command, Intent, Pipeline, register


class Hold:
    def reset(self, ctx):
        pass

    def update(self, t_ns, obs):
        return Intent(("A",), np.array([1.0]))


class Gain:
    def __init__(self, gain):
        self.gain = gain

    def reset(self, ctx):
        pass

    def command(self, t_ns, obs, intent):
        hand = obs.get("hand/pose")
        twist = np.zeros(6)
        if hand is not None:
            twist[:3] = -self.gain * hand[:3]
        return Command(twist=twist)


def make(gain=0.5, fail=False):
    if fail:
        raise RuntimeError("the factory was told to fail")
    return Pipeline("gain-ctl", Hold(), Gain(gain), ("hand/pose",), {"gain": gain})
'''

REGISTERING = (
    CONTROLLER
    + """

@register("registered-gain", inputs=("hand/pose",), summary="the plugin's registered pipeline")
def make_registered(gain=0.25):
    return Pipeline("registered-gain", Hold(), Gain(gain), ("hand/pose",), {"gain": gain})
"""
)


@pytest.fixture()
def registering(tmp_path, monkeypatch) -> Path:
    """A plugin module that registers a pipeline on import, into a copy of the registry that is
    put back after the test (so no other test sees its pipeline)."""
    from replay.pipelines import REGISTRY

    REGISTRY.names()  # our own pipelines registered first, so that the copy holds them
    monkeypatch.setattr(REGISTRY, "_items", dict(REGISTRY._items))
    monkeypatch.setattr(plugins, "_LOADED", list(plugins._LOADED))  # nor later jobs carry it
    path = tmp_path / f"registering_{tmp_path.name[-8:].replace('-', '_')}.py"
    path.write_text(REGISTERING)
    return path


@pytest.fixture()
def controller(tmp_path) -> Path:
    path = tmp_path / f"ctl_{tmp_path.name[-8:].replace('-', '_')}.py"  # a new module per test
    path.write_text(CONTROLLER)
    return path


def test_a_file_spec_is_imported_once_under_a_name_from_its_path(controller):
    factory = load_spec(f"{controller}:make")
    assert factory.__module__ == plugins.file_module_name(controller)
    assert factory.__module__.startswith(plugins.FILE_MODULE_PREFIX)
    assert load_spec(f"{controller}:make") is factory  # the same module, not imported again
    other = controller.with_name("other.py")
    assert plugins.file_module_name(other) != plugins.file_module_name(controller)
    pipe = make_pipeline(f"{controller}:make", gain=0.2)
    assert pipe.name == "gain-ctl" and pipe.params == {"gain": 0.2}


def test_spec_errors_are_one_line_naming_the_spec(controller, tmp_path):
    with pytest.raises(PluginError, match=r"missing.py:make: no such file"):
        make_pipeline(f"{tmp_path}/missing.py:make")
    with pytest.raises(PluginError, match=r"has no attribute 'nope'"):
        make_pipeline(f"{controller}:nope")
    with pytest.raises(PluginError, match=r"no such module"):
        make_pipeline("no_such_package.sub:make")
    with pytest.raises(ValueError, match=r"has no parameter 'speed'; it has: gain, fail"):
        make_pipeline(f"{controller}:make", speed=1)
    with pytest.raises(PluginError) as info:
        make_pipeline("no-such-pipeline")
    text = str(info.value)
    assert "\n" not in text and "known: " in text and "nearest-goal" in text and "--plugin" in text


def test_a_factory_that_raises_is_a_plugin_failure_with_the_plugins_frames(controller):
    with pytest.raises(PluginFailure) as info:
        make_pipeline(f"{controller}:make", fail=True)
    assert "the factory was told to fail" in str(info.value)
    shown = info.value.user_traceback()
    assert str(controller) in shown and "replay/pipelines/registry.py" not in shown
    assert plugins.blame(info.value.__cause__)[0] == str(controller)


def test_a_plugin_module_registers_its_pipelines_and_the_environment_names_more(
    registering, monkeypatch, tmp_path
):
    extra = tmp_path / "extra_plugin.py"
    extra.write_text(
        "from replay.metrics import metric\n"
        "@metric('extra_plugin_metric', 's', 'extra', True)\n"
        "def m(run):\n    '''Always one second, for the test.'''\n    return 1.0\n"
    )
    monkeypatch.setenv(plugins.ENV_VAR, f"{extra}")
    loaded = plugins.load_plugins([str(registering)])
    assert str(registering.resolve()) in loaded and str(extra.resolve()) in loaded
    assert "registered-gain" in pipelines()
    from replay.metrics import metrics

    assert metrics("extra")["extra_plugin_metric"].unit == "s"
    with pytest.raises(PluginError, match="no such plugin file"):
        plugins.load_plugins([str(tmp_path / "gone.py")], env=False)


def _fake_distribution(root: Path, group: str, entries: dict[str, str], modules: dict[str, str]) -> None:
    """An installed distribution on ``root``: its modules and a dist-info with entry points."""
    for name, text in modules.items():
        (root / f"{name}.py").write_text(textwrap.dedent(text))
    info = root / "fake_hrc_plugin-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-hrc-plugin\nVersion: 1.2.3\n")
    (info / "top_level.txt").write_text("\n".join(modules) + "\n")
    (info / "RECORD").write_text("".join(f"{m}.py,,\n" for m in modules))
    lines = "".join(f"{k} = {v}\n" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[{group}]\n{lines}")


def test_entry_points_are_loaded_lazily_and_recorded_with_their_distribution(tmp_path, monkeypatch):
    _fake_distribution(
        tmp_path,
        "hrc_replay.widgets",
        {"wide": "fake_widget_mod:WIDE", "broken": "fake_widget_missing:X"},
        {"fake_widget_mod": "WIDE = {'width': 3}\n"},
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    reg: Registry[dict] = Registry("widgets", "widget")
    assert reg.names() == ["broken", "wide"]
    assert "fake_widget_mod" not in sys.modules  # listing names imports nothing
    assert reg.get("wide") == {"width": 3}
    assert "fake_widget_mod" in sys.modules
    with pytest.raises(PluginError, match="broken=fake_widget_missing:X"):
        reg.get("broken")
    rec = plugins.provenance("fake_widget_mod:WIDE")
    assert rec["distribution"] == {"name": "fake-hrc-plugin", "version": "1.2.3"}
    assert len(rec["sha256"]) == 64 and "path" not in json.dumps(rec)


def test_the_job_key_follows_the_controllers_source(controller, small_reaching_log):
    spec = f"{controller}:make"
    before = Job(str(small_reaching_log), spec).key()
    assert Job(str(small_reaching_log), spec).key() == before
    controller.write_text(CONTROLLER.replace("-self.gain", "-2 * self.gain"))
    plugins._SHA.clear()  # a new process would hash the file again
    assert Job(str(small_reaching_log), spec).key() != before
    (record,) = Job(str(small_reaching_log), spec).sources()
    assert record["spec"] == f"{controller.name}:make" and str(controller.parent) not in json.dumps(record)


@pytest.fixture()
def small_reaching_log(tmp_path) -> Path:
    from replay.readers.writers import write_mcap
    from replay.studies.reaching.scenario import synthesize

    path = tmp_path / "reaching-p01-t001.mcap"
    write_mcap(synthesize(1, 1, seed=0), path)
    return path


def test_dask_workers_import_the_plugin_modules_a_job_carries(
    registering, controller, small_reaching_log, tmp_path
):
    """A pipeline registered by a --plugin module in this process is unknown to a fresh worker
    unless the job carries the module; serial and Dask files are then identical."""
    loaded = [str(registering.resolve())]
    plugins.load_plugins(loaded, env=False)
    jobs = plan([small_reaching_log], ["registered-gain", f"{controller}:make"], [0], plugins=loaded)
    serial = run_sweep(jobs, tmp_path / "serial", progress=False)
    dask = run_sweep(jobs, tmp_path / "dask", executor="dask", workers=1, progress=False)
    assert serial.statuses() == dask.statuses() == ["ok", "ok"], [r.error for r in dask.results]
    for name in ("results.parquet", "results.csv", "sweep.json"):
        assert (serial.out_dir / name).read_bytes() == (dask.out_dir / name).read_bytes(), name
    (spec_run,) = [r for r in dask.results if r.job.pipeline.endswith(":make")]
    manifest = json.loads(Path(spec_run.out_dir, "manifest.json").read_text())
    assert manifest["config"]["pipeline"] == "gain-ctl"
    assert [r["spec"] for r in manifest["plugins"]] == [registering.name, f"{controller.name}:make"]
    # without the module, the registered name is unknown on the worker: an error row, not a crash
    bare = [Job(str(small_reaching_log), "registered-gain-of-nobody")]
    res = run_sweep(bare, tmp_path / "bare", executor="dask", workers=1, progress=False)
    assert res.statuses() == ["error"] and "unknown pipeline" in res.results[0].error


def test_run_and_compare_give_byte_identical_outputs_for_the_same_log(tmp_path):
    """One way to prepare a log: `run` and `compare` tick a co-manipulation log at its scenario's
    125 Hz, and their outputs.parquet are the same bytes."""
    from typer.testing import CliRunner

    from replay.cli import app
    from replay.readers.writers import write_mcap
    from replay.studies.comanipulation.scenario import synthesize

    log = tmp_path / "logs" / "comanip.mcap"
    log.parent.mkdir()
    write_mcap(synthesize(participant=1, trial=1, seed=0), log)
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(log), "-p", "comanip-passive", "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        app,
        [
            "compare",
            "--logs",
            str(log.parent),
            "--pipelines",
            "comanip-passive",
            "--out",
            str(tmp_path / "cmp"),
        ],
    )
    assert res.exit_code == 0, res.output
    (folder,) = [p for p in (tmp_path / "cmp" / "runs").iterdir() if p.is_dir()]
    one = (tmp_path / "run" / "outputs.parquet").read_bytes()
    assert one == (folder / "outputs.parquet").read_bytes()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["config"]["rate_hz"] == 125.0
    assert len(pd.read_parquet(tmp_path / "run" / "outputs.parquet")) > 0
