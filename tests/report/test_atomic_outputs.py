"""Atomic outputs: ``compare`` and ``report`` killed mid-write leave the previous files intact.

The kill is deterministic: ``REPLAY_ATOMIC_KILL`` (see ``replay.atomic``) makes the child process
SIGKILL itself after the temporary file of the named target is complete and before its rename.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from replay import atomic
from replay.atomic import KILL_ENV, atomic_path, stale_temporaries, write_text_atomic

PIPES = "nearest-goal,complementary-goal"
REPO = Path(__file__).resolve().parents[2]


def _replay(*args: str, kill: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != KILL_ENV}
    if kill:
        env[KILL_ENV] = kill
    return subprocess.run(
        [sys.executable, "-m", "replay", *args], env=env, capture_output=True, text=True, timeout=600
    )


def _ok(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _files(d: Path) -> dict[str, bytes]:
    """Every file under the final names (temporary folders left out), by relative path."""
    out = {}
    for f in sorted(d.rglob("*")):
        rel = f.relative_to(d)
        if f.is_file() and not any(part.startswith(".") for part in rel.parts):
            out[str(rel)] = f.read_bytes()
    return out


def _compare(logs: str, out: Path, kill: str | None = None) -> subprocess.CompletedProcess:
    return _replay("compare", "--logs", logs, "--pipelines", PIPES, "--out", str(out), kill=kill)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Three synthetic reaching logs; ``old``: a finished comparison of the first two; ``new``: the
    same folder after a finished second comparison of all three (what a killed run was writing), so
    that every result file of the two differs."""
    root = tmp_path_factory.mktemp("atomic")
    logs = root / "logs"
    _ok(_replay("synth", "reaching", "--out", str(logs), "--participants", "1", "--trials", "3"))
    old = root / "old"
    _ok(_compare(str(logs / "reaching-p01-t00[12].mcap"), old))
    new = root / "new"
    shutil.copytree(old, new)
    _ok(_compare(str(logs), new))
    return {"root": root, "logs": str(logs), "old": old, "new": new}


def _killed_target(d: Path) -> tuple[Path, Path]:
    """The one target a killed writer left a temporary folder for: (final path, temporary file)."""
    stale = stale_temporaries(d)
    assert len(stale) == 1, stale
    (tmp,) = list(stale[0].iterdir())
    assert stale[0].name.startswith(f".{tmp.name}.")  # a dot name: no reader of the folder sees it
    return stale[0].parent / tmp.name, tmp


def _check_killed(d: Path, old: dict[str, bytes], new: dict[str, bytes], rc: int) -> str:
    """The process died by SIGKILL; the target it was renaming is the previous file, its complete
    new bytes lie only under a temporary name; every other file is the previous one or a complete
    new one. Returns the killed target's relative path."""
    assert rc == -signal.SIGKILL
    target, tmp = _killed_target(d)
    rel = str(target.relative_to(d))
    now = _files(d)
    if rel in old:
        assert now[rel] == old[rel], f"{rel} is no longer the previous file"
    else:
        assert rel not in now
    if not rel.endswith(".rrd"):  # a rerun recording's ids differ from run to run
        assert tmp.read_bytes() == new[rel], "the temporary file was not the complete new one"
    for name, data in now.items():
        if name.endswith(".rrd"):
            continue
        assert data in (old.get(name), new.get(name)), f"{name}: neither the previous nor a complete new file"
    assert set(now) <= set(old) | set(new)
    return rel


@pytest.mark.parametrize("kill", ["*.rrd", "metrics.parquet", "design.json", "report.html"])
def test_compare_killed_mid_write_keeps_the_previous_files(made, kill, tmp_path):
    old, new = _files(made["old"]), _files(made["new"])
    d = tmp_path / "cmp"
    shutil.copytree(made["old"], d)
    proc = _compare(made["logs"], d, kill=kill)
    rel = _check_killed(d, old, new, proc.returncode)
    assert Path(rel).match(kill)
    assert old.get(rel) != new[rel] or rel.endswith(".rrd")  # the test means something: the bytes differ
    if kill == "metrics.parquet":  # nothing after it was written: the whole report is the previous one
        now = _files(d)
        for name in ("metrics.csv", "design.json", "summary.json", "report.md", "report.html"):
            assert now[name] == old[name]
    if kill == "design.json":
        assert _files(d)["metrics.parquet"] == new["metrics.parquet"]


@pytest.mark.parametrize("kill", ["summary.json", "*.png@2", "report.md", "report.html"])
def test_report_killed_mid_write_keeps_the_previous_files(made, kill, tmp_path):
    """The stored results are the new comparison's (a compare stopped before its report); ``replay
    report`` rebuilding from them is killed while it writes; a later report finishes as if nothing
    had happened, the stale temporary folder notwithstanding."""
    new_files = _files(made["new"])
    d = tmp_path / "cmp"
    shutil.copytree(made["old"], d)
    for name in ("metrics.parquet", "metrics.csv", "design.json"):
        shutil.copy2(made["new"] / name, d / name)
    shutil.rmtree(d / "runs")
    shutil.copytree(made["new"] / "runs", d / "runs")
    before = _files(d)
    proc = _replay("report", str(d), kill=kill)
    rel = _check_killed(d, before, new_files, proc.returncode)
    assert before.get(rel) != new_files[rel]
    stale = stale_temporaries(d)
    _ok(_replay("report", str(d)))  # the stale temporary folder is no obstacle and not read
    assert _files(d) == {k: v for k, v in new_files.items() if not k.startswith("rrd/")} | {
        k: v for k, v in _files(d).items() if k.startswith("rrd/")
    }
    assert stale_temporaries(d) == stale  # left as it was: only a writer's own folder is removed


# -- the helpers --------------------------------------------------------------------------------
def _child(code: str, env_kill: str | None, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != KILL_ENV}
    if env_kill:
        env[KILL_ENV] = env_kill
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd, capture_output=True, text=True
    )


WRITE_THREE = """
    from replay.atomic import write_atomic
    for i in range(3):
        for name in ("a.txt", "b.json"):
            write_atomic(name, f"{name} {i}\\n")
    print("done")
"""


def test_kill_hook_fires_at_the_named_match_only(tmp_path):
    (tmp_path / "a.txt").write_text("old a\n")
    proc = _child(WRITE_THREE, "a.txt@2", tmp_path)
    assert proc.returncode == -signal.SIGKILL and "done" not in proc.stdout
    assert (tmp_path / "a.txt").read_text() == "a.txt 0\n"  # the first write went through
    assert (tmp_path / "b.json").read_text() == "b.json 0\n"
    target, tmp = _killed_target(tmp_path)
    assert target == tmp_path / "a.txt" and tmp.read_text() == "a.txt 1\n"


def test_kill_hook_takes_a_glob_and_is_inert_when_nothing_matches(tmp_path):
    proc = _child(WRITE_THREE, "*.json", tmp_path)
    assert proc.returncode == -signal.SIGKILL
    assert (tmp_path / "a.txt").read_text() == "a.txt 0\n" and not (tmp_path / "b.json").exists()
    other = tmp_path / "other"
    other.mkdir()
    proc = _child(WRITE_THREE, "*.png", other)
    assert proc.returncode == 0 and "done" in proc.stdout
    assert stale_temporaries(other) == []
    proc = _child(WRITE_THREE, None, other)
    assert proc.returncode == 0 and (other / "b.json").read_text() == "b.json 2\n"


def test_write_text_atomic_writes_what_write_text_writes(tmp_path):
    text = "Shapiro–Wilk (α = .05)\nline\r\nend"
    (tmp_path / "plain.md").write_text(text)
    write_text_atomic(tmp_path / "atomic.md", text)
    assert (tmp_path / "atomic.md").read_bytes() == (tmp_path / "plain.md").read_bytes()
    write_text_atomic(tmp_path / "sub" / "deeper.md", "x")  # the folder is made
    assert (tmp_path / "sub" / "deeper.md").read_text() == "x"
    assert stale_temporaries(tmp_path) == []


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "metrics.parquet"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("killed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.parquet"]


def test_stale_temporaries_finds_only_writers_folders(tmp_path):
    (tmp_path / ".git").mkdir()  # a dot folder that is no writer's
    (tmp_path / ".cache.d").mkdir()
    (tmp_path / ".cache.d" / "x").write_text("")
    stale = tmp_path / "figures" / ".a-bar.png.k2j_x9"
    stale.mkdir(parents=True)
    (stale / "a-bar.png").write_bytes(b"png")
    assert stale_temporaries(tmp_path) == [stale]


def _replaced(monkeypatch) -> list[str]:
    """The final names that go through ``atomic_path``'s rename."""
    seen: list[str] = []
    real = os.replace

    def replace(src, dst):
        seen.append(Path(dst).name)
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    return seen


def test_metrics_documents_and_models_are_renamed_into_place(monkeypatch, tmp_path):
    from sklearn.tree import DecisionTreeClassifier

    from replay.features import FEATURE_NAMES
    from replay.learn import save_model
    from replay.metrics import write_metrics
    from replay.report.render import write_documents

    seen = _replaced(monkeypatch)
    rows = [{"log_id": "a", "pipeline": "p", "metric": "m", "value": 1.0, "unit": "s"}]
    write_metrics(rows, tmp_path)
    summary = {"unit": "log_id", "pipelines": ["p"], "metrics": {}}
    write_documents(tmp_path, {"provenance": {}}, summary, {"m-bar.png": b"\x89PNG"})
    rng = np.random.default_rng(0)
    tree = DecisionTreeClassifier(max_depth=2).fit(
        rng.normal(size=(30, len(FEATURE_NAMES))), ["WH", "CD", "CP"] * 10
    )
    save_model(tmp_path / "models" / "tree.skops", tree, FEATURE_NAMES)
    assert seen == [
        "metrics.parquet",
        "metrics.csv",
        "m-bar.png",
        "report.md",
        "report.html",
        "tree.skops",
    ]
    assert stale_temporaries(tmp_path) == []


def test_the_label_store_writes_atomically(monkeypatch, tmp_path):
    from replay.labeling import LabelDoc, LabelStore

    seen = _replaced(monkeypatch)
    store = LabelStore(tmp_path)
    store.save(LabelDoc("trial1", "expert", ()))
    assert seen == ["v000001.json", Path(store._paths("trial1", "expert")[0]).name]
    assert stale_temporaries(tmp_path) == []
