"""``replay bench``: speed and memory, measured side by side in one process.

Reader section: one generated log (two 1 kHz ``WrenchStamped`` streams and a 100 Hz
``PoseStamped`` stream) is written as an MCAP file and as a ROS2 bag with MCAP storage.
Three readers decode every message, in turn, ``repeats`` times each:

(a) ``mcap`` with ``mcap-ros2-support``'s decoder, message by message;
(b) rosbags' ``AnyReader`` with ``deserialize`` on the ROS2 bag;
(c) ``replay.readers.open_log`` into canonical streams, on the MCAP file and on the bag.

Medians are reported, with the ratios c/a (same MCAP file) and c/b (same bag). All three
must give the same values, which is checked. Engine section: a baseline pipeline replayed
over a 60 s log with a 1 kHz stream, in log seconds per wall second. Memory section: a
long log (default 1 h) is written window by window, then a fresh process replays it
window by window and reports its own peak resident memory; a second one reads it whole,
for comparison, and its peak is set against the decoded arrays' size (``whole_peak_ratio``;
``whole_peak_ratio_above_baseline`` leaves out the process's peak before it reads, the
interpreter and imports). The child sums every value in blocks, so that its check of the
values adds no copy of a stream to the peak.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..plugins import Registry, instance_of
from ..testing.synthetic import comanipulation_like

WRENCH_TOPICS = ("/human/wrench", "/robot/wrench")
POSE_TOPIC = "/object/pose"


def _values_mcap(path: Path) -> dict[str, np.ndarray]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {t: [] for t in (*WRENCH_TOPICS, POSE_TOPIC)}
    with open(path, "rb") as f:
        for _s, channel, _m, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            if channel.topic in WRENCH_TOPICS:
                w = msg.wrench
                out[channel.topic].append(
                    (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z)
                )
            elif channel.topic == POSE_TOPIC:
                p, q = msg.pose.position, msg.pose.orientation
                out[channel.topic].append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return {k: np.array(v) for k, v in out.items()}


def _values_rosbags(path: Path) -> dict[str, np.ndarray]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {t: [] for t in (*WRENCH_TOPICS, POSE_TOPIC)}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in WRENCH_TOPICS:
                w = msg.wrench
                out[conn.topic].append((w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z))
            else:
                p, q = msg.pose.position, msg.pose.orientation
                out[conn.topic].append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return {k: np.array(v) for k, v in out.items()}


def _values_replay(path: Path) -> dict[str, np.ndarray]:
    from ..readers import open_log

    log = open_log(path)
    return {"/" + name: log[name].values for name in ("human/wrench", "robot/wrench", "object/pose")}


def _median_rate(fn: Callable[[], Any], n_msgs: int, times: list[float]) -> Any:
    t0 = time.perf_counter()
    result = fn()
    times.append(n_msgs / (time.perf_counter() - t0))
    return result


def _decompress_only(path: Path) -> int:
    """Every chunk of an MCAP file decompressed with zstandard (or lz4), nothing else done: the
    chunks found from the summary's chunk index, the file read whole, each chunk's records
    decompressed. The limit a reader of that file approaches; returns the decompressed bytes, so the
    work cannot be skipped."""
    import struct

    import lz4.frame
    import zstandard
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        f.seek(0)
        data = f.read()
    zstd = zstandard.ZstdDecompressor()
    total = 0
    for index in summary.chunk_indexes if summary is not None else ():
        # a Chunk record: opcode, length, start/end time, uncompressed size and CRC, compression
        at = index.chunk_start_offset + 1 + 8 + 8 + 8
        size = struct.unpack_from("<Q", data, at)[0]
        at += 8 + 4
        n = struct.unpack_from("<I", data, at)[0]
        compression = data[at + 4 : at + 4 + n].decode()
        at += 4 + n
        length = struct.unpack_from("<Q", data, at)[0]
        body = data[at + 8 : at + 8 + length]
        if compression == "zstd":
            total += len(zstd.decompress(body, max_output_size=size))
        elif compression == "lz4":
            total += len(lz4.frame.decompress(body))
        else:
            total += len(body)
    return total


def reader_benchmark(duration_s: float, repeats: int, workdir: Path, progress: bool) -> dict[str, Any]:
    from ..readers.writers import write_mcap, write_ros2

    log = comanipulation_like(duration_s)
    n_msgs = sum(len(s) for s in log.streams.values())
    mcap_path, bag_path = workdir / "bench.mcap", workdir / "bench_bag"
    write_mcap(log, mcap_path)
    write_ros2(log, bag_path, storage="mcap")
    rates: dict[str, list[float]] = {"mcap": [], "rosbags": [], "replay": [], "replay_bag": [], "limit": []}
    results = {}
    for i in range(repeats):
        if progress:
            print(f"  reader run {i + 1}/{repeats}", file=sys.stderr)
        # interleaved, so that drift in the machine's speed falls on all readers alike
        results["mcap"] = _median_rate(lambda: _values_mcap(mcap_path), n_msgs, rates["mcap"])
        results["rosbags"] = _median_rate(lambda: _values_rosbags(bag_path), n_msgs, rates["rosbags"])
        results["replay"] = _median_rate(lambda: _values_replay(mcap_path), n_msgs, rates["replay"])
        results["replay_bag"] = _median_rate(lambda: _values_replay(bag_path), n_msgs, rates["replay_bag"])
        _median_rate(lambda: _decompress_only(mcap_path), n_msgs, rates["limit"])
    identical = all(
        np.array_equal(results["replay"][k], results[other][k])
        for other in ("mcap", "rosbags", "replay_bag")
        for k in results["replay"]
    )
    med = {k: statistics.median(v) for k, v in rates.items()}
    return {
        "messages": n_msgs,
        "duration_s": duration_s,
        "repeats": repeats,
        "mcap_msgs_per_s": round(med["mcap"]),
        "rosbags_msgs_per_s": round(med["rosbags"]),
        "replay_msgs_per_s": round(med["replay"]),
        "replay_bag_msgs_per_s": round(med["replay_bag"]),
        "speedup_vs_mcap": round(med["replay"] / med["mcap"], 2),
        "speedup_vs_rosbags": round(med["replay_bag"] / med["rosbags"], 2),
        # the decompression-only limit: every chunk decompressed, nothing decoded (messages over that time)
        "limit_msgs_per_s": round(med["limit"]),
        "fraction_of_limit": round(med["replay"] / med["limit"], 3),
        "identical_values": bool(identical),
    }


_CHILD = r"""
import json, resource, sys, numpy as np
from replay.readers import iter_windows, open_log

def peak():  # this process's own peak: ru_maxrss also keeps the parent's resident size at the fork
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

def checksum(values):  # every value touched, in blocks: no temporary copy of a whole stream
    return sum(float(np.abs(values[i : i + 65536]).sum()) for i in range(0, len(values), 65536))

path, mode = sys.argv[1], sys.argv[2]
baseline = peak()  # the interpreter and the imports, before any reading
n, total, arrays = 0, 0.0, 0
if mode == "windows":
    for w in iter_windows(path, 60.0):
        for s in w.log.streams.values():
            n += len(s); total += checksum(s.values)
else:
    log = open_log(path)
    for s in log.streams.values():
        n += len(s); total += checksum(s.values); arrays += s.t_ns.nbytes + s.values.nbytes
out = {"samples": n, "peak_rss_bytes": peak(), "baseline_rss_bytes": baseline, "array_bytes": arrays}
print(json.dumps(out))
"""


def memory_benchmark(hours: float, workdir: Path, progress: bool) -> dict[str, Any]:
    from ..readers.writers import McapWriter

    path = workdir / "long.mcap"
    window_s = 60.0
    n_windows = max(1, int(round(hours * 3600 / window_s)))
    first = comanipulation_like(window_s, seed=0)
    with McapWriter(path, metadata=first.metadata) as w:
        for i in range(n_windows):
            if progress and i % 10 == 0:
                print(f"  writing the long log: window {i + 1}/{n_windows}", file=sys.stderr)
            piece = comanipulation_like(window_s, seed=i)
            shift = i * int(window_s * 1e9)
            w.write(
                s.__class__(s.name, s.t_ns + shift, s.values, s.columns, s.units, s.frame)
                for s in piece.streams.values()
            )
    out: dict[str, Any] = {"hours": hours, "file_bytes": path.stat().st_size}
    for mode in ("windows", "whole"):
        if progress:
            print(f"  reading the long log ({mode})", file=sys.stderr)
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD, str(path), mode], capture_output=True, text=True, check=True
        )
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        out[f"{mode}_peak_rss_mb"] = round(res["peak_rss_bytes"] / 2**20, 1)
        out[f"{mode}_seconds"] = round(time.perf_counter() - t0, 2)
        out["samples"] = res["samples"]
        if mode == "whole":
            # the decoded arrays (every stream's times and values) against the peak; the peak counts
            # the process's baseline (interpreter and imports, measured before reading) too, and
            # the ratio above the baseline leaves it out
            arrays, base = res["array_bytes"], res["baseline_rss_bytes"]
            out["baseline_rss_mb"] = round(base / 2**20, 1)
            out["whole_arrays_mib"] = round(arrays / 2**20, 1)
            out["whole_peak_ratio"] = round(res["peak_rss_bytes"] / arrays, 3) if arrays else None
            out["whole_peak_ratio_above_baseline"] = (
                round((res["peak_rss_bytes"] - base) / arrays, 3) if arrays else None
            )
    return out


def _wrench_log(seconds: float = 60.0, hz: float = 1000.0):
    """A ``seconds`` log of one ``human/wrench`` stream at ``hz`` (smooth, seeded)."""
    from ..log import EPOCH_NS, WRENCH_COLUMNS, WRENCH_UNITS, Log, Stream

    n = int(seconds * hz)
    t_s = np.arange(n) / hz
    t_ns = EPOCH_NS + np.round(t_s * 1e9).astype(np.int64)
    phase = np.random.default_rng(0).uniform(0, 2 * np.pi, 6)
    values = 10.0 * np.sin(2 * np.pi * 0.3 * t_s[:, None] + phase)
    return Log.from_streams([Stream("human/wrench", t_ns, values, WRENCH_COLUMNS, WRENCH_UNITS, "world")])


def engine_benchmark(repeats: int, progress: bool) -> dict[str, Any]:
    """Open-loop replay at 1 kHz ticks, in log seconds per wall second (medians of ``repeats``,
    interleaved): ``complementary-goal`` over a 60 s reaching log with a 1 kHz hand stream,
    vectorised and step by step; and, over 60 s of a 1 kHz wrench stream, step by step, a pipeline
    that does nothing (``step_overhead_us``: the engine's own cost per tick) and a short proportional
    controller written as a user would write it (``step_x_realtime``; ``replay.bench.controllers``)."""
    from ..engine import run_open_loop
    from ..pipelines import make_pipeline
    from ..scenarios import get_scenario
    from .controllers import null_pipeline, proportional_pipeline

    synthesize = get_scenario("reaching").synthesize  # the baselines' task

    log = synthesize(1, 1, seed=0, hand_hz=1000.0, hold_s=60.0)
    duration = (log.end_ns - log.start_ns) / 1e9
    wrench = _wrench_log()
    wrench_s = (wrench.end_ns - wrench.start_ns) / 1e9
    ticks = len(wrench["human/wrench"])
    rates: dict[str, list[float]] = {"vectorised": [], "step": []}
    null_us: list[float] = []
    user: list[float] = []
    for i in range(repeats):
        if progress:
            print(f"  engine run {i + 1}/{repeats}", file=sys.stderr)
        for mode in rates:
            pipe = make_pipeline("complementary-goal")
            t0 = time.perf_counter()
            run_open_loop(log, pipe, rate_hz=1000.0, seed=0, vectorised=mode == "vectorised")
            rates[mode].append(duration / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        run_open_loop(wrench, null_pipeline(), rate_hz=1000.0, seed=0, vectorised=False)
        null_us.append((time.perf_counter() - t0) / ticks * 1e6)
        t0 = time.perf_counter()
        run_open_loop(wrench, proportional_pipeline(), rate_hz=1000.0, seed=0, vectorised=False)
        user.append(wrench_s / (time.perf_counter() - t0))
    return {
        "log_duration_s": round(duration, 3),
        "tick_hz": 1000.0,
        "pipeline": "complementary-goal",
        "open_loop_x_realtime": round(statistics.median(rates["vectorised"]), 1),
        "step_by_step_x_realtime": round(statistics.median(rates["step"]), 1),
        "step_overhead_us": round(statistics.median(null_us), 3),
        "step_x_realtime": round(statistics.median(user), 1),
        "step_ticks": ticks,
    }


def process_cluster_benchmark(
    n_jobs: int, work: Path, repeats: int = 3, workers: int = 2, rate_hz: float = 2000.0
) -> dict[str, Any]:
    """The sweep benchmark's jobs on a cluster of separate processes (``dask scheduler`` and
    ``workers`` ``dask worker`` commands, ``replay.testing.cluster``), against serial runs,
    alternating: median times, the speed-up, and whether the files are identical."""
    from ..batch import SWEEP_FILES, bench_jobs, run_sweep
    from ..testing.cluster import process_cluster

    jobs = bench_jobs(work / "logs", n_jobs, rate_hz)
    times: dict[str, list[float]] = {"serial": [], "cluster": []}
    outputs = set()
    t0 = time.perf_counter()
    with process_cluster(workers) as address:
        startup = time.perf_counter() - t0
        run_sweep(jobs[: 2 * workers], work / "warm", "dask", scheduler=address, resume=False, progress=False)
        for i in range(repeats):
            for name in times:
                out = work / f"{name}-{i}"
                t0 = time.perf_counter()
                res = run_sweep(
                    jobs,
                    out,
                    "dask" if name == "cluster" else "serial",
                    scheduler=address if name == "cluster" else None,
                    resume=False,
                    progress=False,
                )
                times[name].append(time.perf_counter() - t0)
                if any(s != "ok" for s in res.statuses()):
                    raise RuntimeError(f"{name}: bench jobs failed: {res.statuses()}")
                outputs.add(tuple((out / f).read_bytes() for f in SWEEP_FILES))
    median = {k: statistics.median(v) for k, v in times.items()}
    return {
        "jobs": len(jobs),
        "workers": workers,
        "startup_s": round(startup, 3),
        "serial_s": round(median["serial"], 3),
        "cluster_s": round(median["cluster"], 3),
        "speedup": round(median["serial"] / median["cluster"], 3),
        "identical": len(outputs) == 1,
    }


@dataclass(frozen=True)
class BenchSection:
    """A study's section of ``replay bench``: ``run(work_dir, progress)`` returns its JSON figures,
    stored under ``key``; ``summary_lines(figures)`` says them in a few lines. Registered in the
    entry-point group ``hrc_replay.bench`` under the name ``--skip`` takes."""

    key: str
    title: str
    run: Callable[[Path, bool], dict[str, Any]]
    summary_lines: Callable[[dict[str, Any]], list[str]]


SECTIONS: Registry[BenchSection] = Registry("bench", "bench section", None, instance_of(BenchSection))


def run_benchmarks(
    duration_s: float = 60.0,
    repeats: int = 5,
    memory_hours: float = 1.0,
    progress: bool = True,
    sweep_jobs: int = 40,
    sweep_repeats: int = 3,
    sweep_rate_hz: float = 2000.0,
    skip: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Every benchmark section, as the JSON ``replay bench --json`` prints; the studies' sections
    (``SECTIONS``) but those named in ``skip``."""
    from .. import __version__

    known = [*SECTIONS.names(), "handover"]
    unknown = sorted(set(skip) - set(known))
    if unknown:
        raise ValueError(f"--skip {unknown[0]!r}: no such bench section; known: {', '.join(known)}")
    with tempfile.TemporaryDirectory(prefix="replay-bench-") as tmp:
        work = Path(tmp)
        if progress:
            print("reader benchmark", file=sys.stderr)
        result: dict[str, Any] = {
            "version": __version__,
            "reader": reader_benchmark(duration_s, repeats, work, progress),
        }
        if progress:
            print("engine benchmark", file=sys.stderr)
        result["engine"] = engine_benchmark(repeats, progress)
        if sweep_jobs > 0:
            from ..batch import bench_sweep

            if progress:
                print(f"sweep benchmark ({sweep_jobs} jobs, serial against 2 Dask workers)", file=sys.stderr)
            result["sweep"] = bench_sweep(
                sweep_jobs, 2, work / "sweep", repeats=sweep_repeats, rate_hz=sweep_rate_hz
            )
            if progress:
                print(
                    "sweep on a cluster of separate processes (dask scheduler, 2 dask workers)",
                    file=sys.stderr,
                )
            result["cluster"] = process_cluster_benchmark(
                sweep_jobs, work / "cluster", repeats=sweep_repeats, rate_hz=sweep_rate_hz
            )
        if "handover" not in skip:
            from .handover import handover_benchmark

            if progress:
                print("hand-over benchmark (fit, replay then closed loop, fidelity)", file=sys.stderr)
            result["handover"] = handover_benchmark(work, progress)
        for name, section in SECTIONS.items().items():
            if name in skip:
                continue
            if progress:
                print(section.title, file=sys.stderr)
            result[section.key] = section.run(work / name, progress)
        if memory_hours > 0:
            if progress:
                print("memory benchmark", file=sys.stderr)
            result["memory"] = memory_benchmark(memory_hours, work, progress)
    return result


def summary_lines(result: dict[str, Any]) -> list[str]:
    r = result["reader"]
    lines = [
        f"reader ({r['messages']} messages, median of {r['repeats']} runs):",
        f"  mcap + mcap-ros2-support  {r['mcap_msgs_per_s']:>12,} msg/s",
        f"  rosbags AnyReader         {r['rosbags_msgs_per_s']:>12,} msg/s",
        f"  replay (MCAP file)        {r['replay_msgs_per_s']:>12,} msg/s   x{r['speedup_vs_mcap']} vs mcap",
        f"  replay (ROS2 bag)         {r['replay_bag_msgs_per_s']:>12,} msg/s"
        f"   x{r['speedup_vs_rosbags']} vs rosbags",
        f"  decompression alone       {r['limit_msgs_per_s']:>12,} msg/s   our reader"
        f" {r['fraction_of_limit']} of it",
        f"  identical values: {r['identical_values']}",
    ]
    if "engine" in result:
        e = result["engine"]
        lines += [
            f"engine ({e['pipeline']}, {e['log_duration_s']} s log, 1 kHz stream, "
            f"{e['tick_hz']:.0f} Hz ticks):",
            f"  open loop, vectorised:   x{e['open_loop_x_realtime']} real time",
            f"  open loop, step by step: x{e['step_by_step_x_realtime']} real time",
            f"  step path, a pipeline that does nothing: {e['step_overhead_us']} us a tick"
            f" (x{1e6 / e['step_overhead_us'] / e['tick_hz']:.0f} real time before the user's code)",
            f"  step path, a short proportional controller: x{e['step_x_realtime']} real time",
        ]
    if "sweep" in result:
        s = result["sweep"]
        lines += [
            f"sweep ({s['jobs']} jobs, {s['workers']} workers, median of {len(s['runs_s']['serial'])}):",
            f"  serial {s['serial_s']} s, running 2-worker Dask cluster {s['dask_s']} s: x{s['speedup']}",
            f"  with its own cluster started and closed: {s['cold_s']} s, x{s['cold_speedup']}",
            f"  warm process pool: x{s['pool_speedup']}; identical files: {s['identical']}",
        ]
    if "cluster" in result:
        c = result["cluster"]
        lines += [
            f"sweep on `dask scheduler` + {c['workers']} `dask worker` processes ({c['jobs']} jobs):",
            f"  serial {c['serial_s']} s, cluster {c['cluster_s']} s: x{c['speedup']} "
            f"(start-up {c['startup_s']} s); identical files: {c['identical']}",
        ]
    if "handover" in result:
        lines.append(
            "hand-over (per scenario: fit per log; replayed to half, then closed loop; fidelity from 0 s):"
        )
        for name, h in result["handover"].items():
            rms = ", ".join(f"{k} {v:.3g}" for k, v in h["fidelity"]["stream_rms"].items())
            lines.append(
                f"  {name}: fit {h['fit_ms_per_log']} ms a log, hand-over"
                f" x{h['handover_x_realtime']} real time; fidelity RMS {rms}"
            )
    for section in SECTIONS.items().values():
        if section.key in result:
            lines += section.summary_lines(result[section.key])
    if "memory" in result:
        m = result["memory"]
        lines += [
            f"memory ({m['hours']} h log, {m['samples']} samples, {m['file_bytes'] / 2**20:.0f} MiB file):",
            f"  replay in 60 s windows: peak {m['windows_peak_rss_mb']} MiB ({m['windows_seconds']} s)",
            f"  read whole:             peak {m['whole_peak_rss_mb']} MiB ({m['whole_seconds']} s)",
        ]
        if m.get("whole_arrays_mib"):
            lines.append(
                f"  read whole: decoded arrays {m['whole_arrays_mib']} MiB, peak x{m['whole_peak_ratio']} of"
                f" them (x{m['whole_peak_ratio_above_baseline']} above the {m['baseline_rss_mb']} MiB"
                " of the interpreter and imports)"
            )
    return lines
