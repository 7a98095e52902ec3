// One annotator's segments on the page, with an undo stack of edits.
// A segment is {start, end, label, confidence, note, suggested}; start and end are integers of
// ns from the log's start (exact in a JavaScript number for logs shorter than 104 days); the
// server gets absolute ns as strings of digits (origin + offset, in BigInt).

function problem(segs) {
  for (const s of segs) {
    if (!(s.end > s.start)) return `a segment must end after it starts (${s.label})`;
  }
  for (let i = 1; i < segs.length; i++) {
    if (segs[i].start < segs[i - 1].end) {
      return `${segs[i].label} at ${(segs[i].start / 1e9).toFixed(3)} s overlaps ${segs[i - 1].label}`;
    }
  }
  return null;
}

export class Labels {
  constructor() {
    this.segments = [];
    this.version = 0;
    this.history = [];  // segment lists before each edit (Ctrl+Z)
    this.dirty = false;
  }

  load(doc) {
    this.segments = doc.segments.map((s) => ({
      start: s.start_rel_ns, end: s.end_rel_ns, label: s.label,
      confidence: s.confidence, note: s.note, suggested: s.suggested,
    }));
    this.version = doc.version;
    this.dirty = false;
  }

  // Replace the segments by `next` if they are valid; returns null or the reason they are not.
  apply(next) {
    const segs = next.map((s) => ({ ...s })).sort((a, b) => a.start - b.start);
    const why = problem(segs);
    if (why) return why;
    this.history.push(this.segments);
    this.segments = segs;
    this.dirty = true;
    return null;
  }

  add(seg) {
    const s = { confidence: null, note: "", suggested: false, ...seg };
    if (s.end < s.start) [s.start, s.end] = [s.end, s.start];
    return this.apply([...this.segments, s]);
  }

  // Change segment i; returns [reason or null, the segment's index after sorting].
  update(i, patch) {
    const next = this.segments.map((s, j) => (j === i ? { ...s, ...patch, suggested: false } : s));
    const s = next[i];
    if (s.end < s.start) [s.start, s.end] = [s.end, s.start];
    const why = this.apply(next);
    if (why) return [why, i];
    return [null, this.segments.findIndex((x) => x.start === s.start && x.end === s.end)];
  }

  remove(i) {
    return this.apply(this.segments.filter((_, j) => j !== i));
  }

  undo() {
    if (!this.history.length) return false;
    this.segments = this.history.pop();
    this.dirty = true;
    return true;
  }

  // The index of the segment containing `ns`, or -1.
  at(ns) {
    return this.segments.findIndex((s) => s.start <= ns && ns < s.end);
  }

  body(originNs) {
    const abs = (rel) => (originNs + BigInt(rel)).toString();
    return {
      based_on_version: this.version,
      segments: this.segments.map((s) => ({
        start_ns: abs(s.start), end_ns: abs(s.end), label: s.label,
        confidence: s.confidence, note: s.note || "", suggested: !!s.suggested,
      })),
    };
  }
}
