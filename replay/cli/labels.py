"""``replay label ...``: the label store, suggestions, agreement, interchange, views, the web page."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ..labeling.schema import DEFAULT_LABEL_SET
from .common import Commands, PathArg, _log_id, _names, _saved_labels, err

LabelsDir = Annotated[Path, typer.Option(help="The label store's directory.")]
LogId = Annotated[str, typer.Option(help="The log id whose labels are meant.")]
SampleRate = Annotated[float, typer.Option(help="Samples per second at which labels are compared.")]

commands = Commands(
    "label",
    "Label segments of logs: suggestions, agreement, merging, import and export (CSV, Label Studio),"
    " rerun views.",
)
LabelFormat = Annotated[str, typer.Option("--format", help="csv or label-studio (Label Studio's JSON).")]
AnnotatorOpt = Annotated[str, typer.Option(help="Whose labels (the annotator's name in the store).")]


@commands.command("agree")
def label_agree(
    a: Annotated[str, typer.Argument(help="The first annotator's name.")],
    b: Annotated[str, typer.Argument(help="The second annotator's name.")],
    labels: LabelsDir,
    log: LogId,
    rate: SampleRate = 100.0,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Cohen's kappa, per-class agreement, the confusion matrix and boundary offsets of two annotators."""
    from dataclasses import asdict

    from ..labeling import LabelStore
    from ..labeling.agreement import agreement

    store = LabelStore(labels)
    docs = _saved_labels(store, log, (a, b))
    res = agreement(docs[0].segments, docs[1].segments, rate_hz=rate)
    if json_out:
        print(json.dumps(asdict(res), indent=2))
        return
    print(res.report())
    width = max(len(x) for x in res.labels) + 2
    print(f"{a} \\ {b}".ljust(width) + "".join(x.rjust(width) for x in res.labels))
    for lab, row in zip(res.labels, res.confusion, strict=True):
        print(lab.ljust(width) + "".join(str(n).rjust(width) for n in row))
    for lab, c in res.per_class.items():
        print(
            f"  {lab}: agreement {c['agreement']:.3f} ({c['both']} samples both, {c['a']} {a}, {c['b']} {b})"
        )


@commands.command("merge")
def label_merge(
    a: Annotated[str, typer.Argument(help="The first annotator's name.")],
    b: Annotated[str, typer.Argument(help="The second annotator's name.")],
    labels: LabelsDir,
    log: LogId,
    rule: Annotated[
        str, typer.Option(help="Where they disagree: prefer-a, prefer-b or disputed.")
    ] = "disputed",
    into: Annotated[str, typer.Option(help="The annotator name the consensus is saved under.")] = "consensus",
    rate: SampleRate = 100.0,
) -> None:
    """A consensus of two annotators: agreement kept, disagreement by the rule; saved as a new version."""
    from dataclasses import replace

    from ..labeling import LabelStore
    from ..labeling.agreement import merge

    store = LabelStore(labels)
    docs = _saved_labels(store, log, (a, b))
    merged = merge(docs[0].segments, docs[1].segments, rule, rate, into)
    current = store.load(log, into)
    saved = store.save(
        replace(current, segments=tuple(merged), label_set=docs[0].label_set),
        note=f"merge of {a} and {b} ({rule})",
    )
    err.print(f"saved {len(merged)} segments as {into}, version {saved.version}", markup=False)


@commands.command("export")
def label_export(
    annotator: Annotated[str, typer.Argument(help="Whose labels.")],
    out: Annotated[Path, typer.Argument(help="The CSV file to write.")],
    labels: LabelsDir,
    log: LogId,
    origin_ns: Annotated[int, typer.Option(help="Log time (ns) written as 0 s (the log's start).")] = 0,
    fmt: LabelFormat = "csv",
) -> None:
    """Write one annotator's segments as CSV (start_s, end_s, label, ...) or a Label Studio task."""
    from ..labeling import LabelStore
    from ..labeling.interchange import write_segments_csv
    from ..labeling.label_studio import write_label_studio

    if fmt not in ("csv", "label-studio"):
        raise ValueError(f"--format must be csv or label-studio, not {fmt!r}")
    (doc,) = _saved_labels(LabelStore(labels), log, (annotator,))
    if fmt == "csv":
        write_segments_csv(list(doc.segments), out, origin_ns)
    else:
        write_label_studio(doc, out, origin_ns)
    err.print(f"wrote {len(doc.segments)} segments to {out}", markup=False)


@commands.command("import")
def label_import(
    annotator: Annotated[str, typer.Argument(help="Whose labels they become.")],
    src: Annotated[
        Path, typer.Argument(help="A CSV (start_s, end_s, label, ...) or a Label Studio JSON file.")
    ],
    labels: LabelsDir,
    log: LogId,
    origin_ns: Annotated[
        int | None,
        typer.Option(
            help="Log time (ns) that 0 s in the file stands for (default 0; Label Studio: its own)."
        ),
    ] = None,
    label_set: Annotated[str | None, typer.Option(help="Check the labels against this label set.")] = None,
    fmt: LabelFormat = "csv",
) -> None:
    """Add a CSV or Label Studio file of segments to the store as a new version of one annotator's labels."""
    from dataclasses import replace

    from ..labeling import LabelStore, get_label_set, validate
    from ..labeling.interchange import read_segments_csv
    from ..labeling.label_studio import read_label_studio

    if fmt == "csv":
        pairs = [(s, False) for s in read_segments_csv(src, origin_ns or 0)]
    elif fmt == "label-studio":
        pairs = read_label_studio(src, log, origin_ns)
    else:
        raise ValueError(f"--format must be csv or label-studio, not {fmt!r}")
    segs = [replace(s, annotator=annotator) for s, _ in pairs]
    problems = validate(segs, get_label_set(label_set) if label_set else None)
    if problems:
        raise ValueError(
            f"{src}: {problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
        )
    store = LabelStore(labels)
    saved = store.save(
        replace(
            store.load(log, annotator),
            segments=tuple(segs),
            suggested=tuple(f for _, f in pairs),
            label_set=label_set or "",
        ),
        note=f"import of {src.name}",
    )
    err.print(f"imported {len(segs)} segments as {annotator}, version {saved.version}", markup=False)


@commands.command("suggest")
def label_suggest(
    log: PathArg,
    labels: LabelsDir,
    annotator: AnnotatorOpt,
    source: Annotated[str, typer.Option("--from", help="ground-truth, run or changepoints.")],
    of: Annotated[
        str, typer.Option(help="--from ground-truth: whose segments in the log ('*': everyone's).")
    ] = "ground-truth",
    run_dir: Annotated[Path | None, typer.Option("--run", help="--from run: a run directory.")] = None,
    stream: Annotated[str, typer.Option(help="--from run: the stream of class indices.")] = "debug/pattern",
    column: Annotated[str | None, typer.Option(help="--from run: its column (if it has several).")] = None,
    classes: Annotated[
        str | None,
        typer.Option(help="--from run: class names by index, e.g. WH,CD,CP (default: the label set)."),
    ] = None,
    streams: Annotated[
        str | None,
        typer.Option(help="--from changepoints: streams or stream:column, comma-separated."),
    ] = None,
    method: Annotated[str, typer.Option(help="--from changepoints: pelt or binseg.")] = "pelt",
    model: Annotated[
        str, typer.Option(help="--from changepoints: ruptures cost (l2, l1, rbf, normal).")
    ] = "l2",
    rate: Annotated[float, typer.Option(help="--from changepoints: resampling rate (Hz).")] = 20.0,
    penalty: Annotated[
        float | None, typer.Option(help="--from changepoints: penalty (default 3 d ln n).")
    ] = None,
    n_bkps: Annotated[int | None, typer.Option(help="--from changepoints with binseg: this many.")] = None,
    label: Annotated[
        str | None,
        typer.Option(help="--from changepoints: labels cycled over the segments (default: the label set's)."),
    ] = None,
    min_s: Annotated[
        float | None,
        typer.Option(help="Drop suggestions shorter than this (s); default 0, changepoints 0.5."),
    ] = None,
    label_set: Annotated[
        str | None,
        typer.Option(
            help="The label set (default: the annotator's, else the log scenario's, else comanipulation)."
        ),
    ] = None,
) -> None:
    """Pre-label a log from its ground truth, a run's predictions or change points; saved as suggestions."""
    from ..labeling import LabelStore, get_label_set, validate
    from ..labeling import suggest as sg
    from ..labeling.logview import label_set_for
    from ..readers import open_log

    if source not in sg.SOURCES:
        raise ValueError(f"--from must be one of {', '.join(sg.SOURCES)}, not {source!r}")
    data = open_log(log)
    store, log_id = LabelStore(labels), _log_id(data, log)
    current = store.load(log_id, annotator)
    set_name = label_set or current.label_set or label_set_for(data, DEFAULT_LABEL_SET).name
    chosen_set = get_label_set(set_name)
    names = chosen_set.names
    if source == "ground-truth":
        segs = sg.from_log_segments(data, of)
        segs = [s for s in segs if s.end_ns - s.start_ns >= (min_s or 0.0) * 1e9]
    elif source == "run":
        if run_dir is None:
            raise ValueError("--from run needs --run DIR")
        idx = sg.run_stream(run_dir, stream, log, log_id)
        segs = sg.from_index_stream(idx, _names(classes) or names, column, min_s or 0.0, data.end_ns)
    else:
        segs = sg.from_changepoints(
            data,
            _names(streams),
            _names(label) or names,
            method=method,
            model=model,
            rate_hz=rate,
            penalty=penalty,
            n_bkps=n_bkps,
            min_s=0.5 if min_s is None else min_s,
        )
    problems = validate(segs, chosen_set)
    if problems:
        raise ValueError(f"suggestions from {source}: {problems[0]}")
    doc = sg.add_suggestions(current, segs, set_name)
    saved = store.save(doc, note=f"suggest from {source}")
    err.print(
        f"saved {sum(sg.flags(saved))} suggestions for {annotator} of {log_id}, version {saved.version}; "
        "accept them with `replay label accept`",
        markup=False,
    )


@commands.command("accept")
def label_accept(
    log: Annotated[str, typer.Argument(help="A log file (its log_id is used) or a log id.")],
    labels: LabelsDir,
    annotator: AnnotatorOpt,
    all_: Annotated[bool, typer.Option("--all", help="Accept every suggestion.")] = False,
    index: Annotated[
        list[int] | None, typer.Option(help="Accept the segment with this index (repeatable).")
    ] = None,
) -> None:
    """Accept suggestions: their flag is cleared, saved as a new version."""
    from ..labeling import LabelStore
    from ..labeling.suggest import accept, flags

    if all_ == bool(index):
        raise ValueError("give --all or --index (not both)")
    log_id = log
    if Path(log).exists():
        from ..readers import open_log

        log_id = _log_id(open_log(Path(log)), Path(log))
    store = LabelStore(labels)
    (doc,) = _saved_labels(store, log_id, (annotator,))
    before = sum(flags(doc))
    if not before:
        raise ValueError(f"labels of {log_id} by {annotator}: no suggestions to accept")
    new = accept(doc, None if all_ else index)
    saved = store.save(new, note="accept " + ("all" if all_ else ", ".join(map(str, index or []))))
    err.print(
        f"accepted {before - sum(flags(saved))} suggestions of {annotator}, version {saved.version}",
        markup=False,
    )


@commands.command("view")
def label_view(
    log: PathArg,
    labels: LabelsDir,
    out: Annotated[Path, typer.Option(help="The .rrd file to write.")],
    annotators: Annotated[
        str | None, typer.Option(help="Comma-separated annotators (default: all in the store).")
    ] = None,
    pair: Annotated[
        str | None, typer.Option(help="A,B: whose disagreement to show (default: the first two).")
    ] = None,
    rate: SampleRate = 100.0,
) -> None:
    """A rerun recording of the log with each annotator's labels and where two of them disagree."""
    from ..labeling import LabelStore
    from ..labeling.views import labels_to_rrd
    from ..readers import open_log

    data = open_log(log)
    store, log_id = LabelStore(labels), _log_id(data, log)
    docs = _saved_labels(store, log_id, tuple(_names(annotators) or store.annotators(log_id)))
    two = _names(pair)
    if pair is not None and len(two) != 2:
        raise ValueError(f"--pair takes two annotators, A,B, not {pair!r}")
    labels_to_rrd(data, docs, out, (two[0], two[1]) if two else None, rate)
    err.print(
        f"wrote {out}: labels of {log_id} by {', '.join(d.annotator for d in docs) or 'nobody'}", markup=False
    )


@commands.command("serve")
def label_serve(
    logs: Annotated[list[Path], typer.Argument(help="The logs to label (the page names them by position).")],
    labels: LabelsDir,
    annotator: Annotated[str, typer.Option(help="Whose labels the page edits (the name in the store).")],
    host: Annotated[
        str, typer.Option(help="Address to listen on; any but loopback needs the printed token.")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on (0: any free port).")] = 8765,
    label_set: Annotated[
        str, typer.Option(help="Label set for logs whose metadata 'scenario' names none.")
    ] = DEFAULT_LABEL_SET,
    stream: Annotated[
        list[str] | None, typer.Option("--stream", help="Another plot: NAME or NAME:col,col (repeatable).")
    ] = None,
) -> None:
    """The labelling web page: plots, a top view, segments by keyboard; Ctrl-C stops it."""
    from ..labeling.logview import parse_stream_option
    from ..labeling.server import make_server

    panels = [parse_stream_option(s) for s in stream or []]
    srv = make_server(list(logs), labels, annotator, host, port, label_set, panels)
    print(f"labelling {len(logs)} log(s) as {annotator}: open {srv.url}", flush=True)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        err.print("stopped", markup=False)
    finally:
        srv.server_close()
