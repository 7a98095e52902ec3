"""``replay label serve``: the labelling web page and its JSON API (stdlib ``http.server``).

Security, in the order a request meets it:

- Logs are addressed by their index in the command line's list (``/api/log/<i>/...``);
  nothing from a request is ever joined to a file-system path. The page's own files are read
  from the package once, at start, into a fixed table of names.
- Bound to a loopback address (the default, 127.0.0.1), the ``Host`` header must name a
  loopback host too, which keeps other web sites out through DNS rebinding. Bound to any
  other address, every request needs the token (``?token=`` on the page's URL, which sets
  a same-site cookie, or the ``X-Replay-Token`` header); the token is made at start unless given.
- Writes (``PUT``, ``POST``) need ``Content-Type: application/json`` and, where the browser
  sends an ``Origin``, the server's own; bodies are at most ``MAX_BODY`` bytes and are
  checked field by field (``bodies.py``) before anything is saved.

API (times ``t``, ``t0``, ``t1`` in s from the log's start; segments in absolute ns):
``GET /api/logs``, ``GET /api/log/<i>/meta``, ``GET /api/log/<i>/envelope?stream=S&t0=&t1=&n=
[&columns=a,b]``, ``GET /api/log/<i>/frame?t=``, ``GET|PUT /api/log/<i>/labels``,
``POST /api/log/<i>/undo`` (body ``{"based_on_version": v}``), ``GET /api/log/<i>/rrd`` (also
as ``/api/log/<i>/recording.rrd``: ``rerun URL`` opens it), a rerun recording with the saved labels.
Errors are ``{"error": message}`` with 400 (bad request), 401 (token), 403, 404, 405, 409
(``LabelConflict``: saved meanwhile by another tab), 413 or 415.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import re
import secrets
import shutil
import tempfile
import threading
from http.cookies import CookieError, SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from ..prepare import prepare_log
from .bodies import BadBody, based_on, doc_json, labels_doc, parse_json
from .logview import LogView, Panel, default_panels, label_set_for
from .schema import DEFAULT_LABEL_SET, get_label_set
from .store import LabelConflict, LabelStore, _name

MAX_BODY = 2 * 1024 * 1024
STATIC = {  # URL path -> (file in replay/labeling/static, content type)
    "/": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/timeline.js": ("timeline.js", "text/javascript; charset=utf-8"),
    "/topview.js": ("topview.js", "text/javascript; charset=utf-8"),
    "/labels.js": ("labels.js", "text/javascript; charset=utf-8"),
    "/app.css": ("app.css", "text/css; charset=utf-8"),
}
CSP = "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
# ".../recording.rrd" is ".../rrd" under a name the rerun viewer opens from a URL (it wants ".rrd")
_LOG_PATH = re.compile(r"^/api/log/([0-9]{1,6})/(meta|envelope|frame|labels|undo|rrd|recording\.rrd)$")
_LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}


class HTTPError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses; any other name counts as not."""
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class LabelServer(ThreadingHTTPServer):
    """The HTTP server with what the handlers read: logs, store, annotator, token."""

    daemon_threads = True

    def __init__(
        self,
        address: tuple[str, int],
        views: list[LogView],
        store: LabelStore,
        annotator: str,
        token: str | None,
    ) -> None:
        super().__init__(address, Handler)
        self.views, self.store, self.token = views, store, token
        self.annotator = _name("annotator", annotator)
        self.loopback = is_loopback(address[0])
        pkg = resources.files("replay.labeling") / "static"
        self.static = {url: (pkg.joinpath(f).read_bytes(), ct) for url, (f, ct) in STATIC.items()}
        self._rrd_lock = threading.Lock()
        self._rrd_dir = Path(tempfile.mkdtemp(prefix="replay-label-rrd-"))

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        shown = f"[{shown}]" if ":" in shown else shown
        return f"http://{shown}:{port}/" + (f"?token={self.token}" if self.token else "")

    def server_close(self) -> None:
        super().server_close()
        shutil.rmtree(self._rrd_dir, ignore_errors=True)

    def rrd(self, view: LogView) -> Path:
        """A rerun recording of the log with the current labels (made once per label version)."""
        from ..viz import log_to_rrd

        doc = self.store.load(view.log_id, self.annotator)
        path = self._rrd_dir / f"{view.index}-v{doc.version}.rrd"
        with self._rrd_lock:
            if not path.is_file():
                log = view.log.replace(segments=view.log.segments + doc.segments)
                tmp = log_to_rrd(log, path.with_suffix(".tmp"))
                tmp.replace(path)
        return path


def make_server(
    paths: list[str | Path],
    labels: str | Path,
    annotator: str,
    host: str = "127.0.0.1",
    port: int = 8765,
    label_set: str = DEFAULT_LABEL_SET,
    streams: list[Panel] | None = None,
    token: str | None = None,
) -> LabelServer:
    """Open every log once and bind the server (``port`` 0: any free port); ``serve_forever`` runs it.

    Off loopback a token is required: ``token``, or a fresh random one.
    """
    if not paths:
        raise ValueError("no logs to label")
    _name("annotator", annotator)
    get_label_set(label_set)  # an unknown one is an error that lists the known ones
    views: list[LogView] = []
    for i, p in enumerate(paths):
        log = prepare_log(p).log  # as `replay run` reads it: a recorded station adopted
        log_id = _name("log id", str(log.metadata.get("log_id") or Path(p).stem))
        if any(v.log_id == log_id for v in views):
            raise ValueError(f"{p}: log id {log_id!r} is also the id of another log on the command line")
        views.append(LogView(i, Path(p), log, log_id, label_set_for(log, label_set), []))
        views[-1].panels = default_panels(log, list(streams or []))
    if token is None and not is_loopback(host):
        token = secrets.token_urlsafe(24)
    try:
        return LabelServer((host, port), views, LabelStore(labels), annotator, token)
    except OSError as exc:  # a port in use, an address not of this machine
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None


def _one(query: dict[str, list[str]], key: str) -> str:
    if key not in query:
        raise HTTPError(400, f"missing parameter {key!r}")
    return query[key][0]


def _float(query: dict[str, list[str]], key: str) -> float:
    try:
        v = float(_one(query, key))
    except ValueError:
        raise HTTPError(400, f"parameter {key!r} must be a number (s), not {query[key][0]!r}") from None
    if not math.isfinite(v) or abs(v) > 1e9:
        raise HTTPError(400, f"parameter {key!r} must be a finite time in s")
    return v


class Handler(BaseHTTPRequestHandler):
    server: LabelServer
    server_version = "hrc-replay-label"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:  # quiet: requests carry the token
        pass

    # -- plumbing -------------------------------------------------------------------------
    def _send(self, status: int, body: bytes, ctype: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Content-Security-Policy", CSP)
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _guard(self, query: dict[str, list[str]]) -> dict[str, str]:
        """The Host and token rules; returns headers to add (the token cookie)."""
        try:
            host = urlsplit("//" + (self.headers.get("Host") or "")).hostname or ""
        except ValueError:
            host = ""
        if self.server.loopback and not is_loopback(host):
            raise HTTPError(403, f"this server answers only to loopback host names, not {host!r}")
        token = self.server.token
        if token is None:
            return {}
        cookie = SimpleCookie()
        try:
            cookie.load(self.headers.get("Cookie") or "")
        except CookieError:
            pass  # a malformed cookie header counts as no cookie
        given = [
            self.headers.get("X-Replay-Token"),
            cookie["replay_token"].value if "replay_token" in cookie else None,
        ]
        given.append(query.get("token", [None])[0])
        if not any(g is not None and hmac.compare_digest(g.encode(), token.encode()) for g in given):
            raise HTTPError(401, "a token is required: open the URL that `replay label serve` printed")
        return {"Set-Cookie": f"replay_token={token}; HttpOnly; SameSite=Strict; Path=/"}

    def _view(self, index: str) -> LogView:
        i = int(index)
        if i >= len(self.server.views):
            raise HTTPError(404, f"no log {i}: this server has logs 0 to {len(self.server.views) - 1}")
        return self.server.views[i]

    def _body(self) -> dict[str, Any]:
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise HTTPError(415, f"the body must be application/json, not {ctype or 'missing'!r}")
        origin = self.headers.get("Origin")
        if origin is not None and origin != f"http://{self.headers.get('Host', '')}":
            raise HTTPError(403, f"a write from another origin ({origin}) is refused")
        try:
            length = int(self.headers.get("Content-Length") or "")
        except ValueError:
            raise HTTPError(411, "Content-Length is required") from None
        if not 0 <= length <= MAX_BODY:
            raise HTTPError(413, f"the body is {length} bytes, at most {MAX_BODY}")
        try:
            return parse_json(self.rfile.read(length))
        except BadBody as exc:
            raise HTTPError(400, str(exc)) from None

    def _handle(self, method: str) -> None:
        url = urlsplit(self.path)
        try:
            try:
                query = parse_qs(url.query, keep_blank_values=True, max_num_fields=20)
            except ValueError:
                raise HTTPError(400, "too many query parameters") from None
            extra = self._guard(query)
            self._route(method, url.path, query, extra)
        except HTTPError as exc:
            if method in ("PUT", "POST"):
                self.close_connection = True  # the body may be unread
            self._json(exc.status, {"error": str(exc)})
        except (BadBody, ValueError) as exc:
            self._json(400, {"error": str(exc)})
        except LabelConflict as exc:
            self._json(409, {"error": str(exc)})
        except Exception as exc:  # a bug: say so to the page rather than drop the connection
            self._json(500, {"error": f"internal error: {type(exc).__name__}: {exc}"})
            raise

    def do_GET(self) -> None:
        self._handle("GET")

    def do_HEAD(self) -> None:
        self._handle("GET")  # _send leaves the body out

    def do_PUT(self) -> None:
        self._handle("PUT")

    def do_POST(self) -> None:
        self._handle("POST")

    def do_DELETE(self) -> None:
        self._handle("DELETE")  # answered 405

    # -- routes ---------------------------------------------------------------------------
    def _route(self, method: str, path: str, query: dict[str, list[str]], extra: dict[str, str]) -> None:
        if path in self.server.static:
            if method != "GET":
                raise HTTPError(405, f"{method} {path} is not allowed")
            body, ctype = self.server.static[path]
            return self._send(200, body, ctype, extra if path == "/" else None)
        if path == "/favicon.ico":
            return self._send(204, b"", "image/x-icon")
        if path == "/api/logs":
            if method != "GET":
                raise HTTPError(405, f"{method} {path} is not allowed")
            views = self.server.views
            logs = [{"index": v.index, "file": v.path.name, "log_id": v.log_id} for v in views]
            return self._json(200, {"annotator": self.server.annotator, "logs": logs})
        m = _LOG_PATH.match(path)
        if m is None:
            raise HTTPError(404, f"no such page or API: {path}")
        view, what = self._view(m.group(1)), m.group(2)
        allowed = {"labels": ("GET", "PUT"), "undo": ("POST",)}.get(what, ("GET",))
        if method not in allowed:
            raise HTTPError(405, f"{method} {path} is not allowed (use {' or '.join(allowed)})")
        store, annotator = self.server.store, self.server.annotator
        if what == "meta":
            return self._json(200, {**view.meta(), "annotator": annotator})
        if what == "envelope":
            stream = _one(query, "stream")
            cols = [c for c in query.get("columns", [""])[0].split(",") if c] or None
            try:
                n = int(_one(query, "n"))
            except ValueError:
                raise HTTPError(400, "parameter 'n' must be an integer (buckets)") from None
            try:
                env = view.envelope_json(stream, cols, _float(query, "t0"), _float(query, "t1"), n)
            except KeyError as exc:
                raise HTTPError(404, exc.args[0]) from None
            return self._json(200, env)
        if what == "frame":
            return self._json(200, view.frame(_float(query, "t")))
        if what == "labels" and method == "GET":
            return self._json(200, doc_json(store.load(view.log_id, annotator), view.origin_ns))
        if what == "labels":
            doc = labels_doc(
                self._body(), view.log_id, annotator, view.label_set, view.origin_ns, view.end_ns
            )
            return self._json(200, doc_json(store.save(doc), view.origin_ns))
        if what == "undo":
            body = self._body()
            saved = store.undo(view.log_id, annotator, based_on(body))
            return self._json(200, doc_json(saved, view.origin_ns))
        return self._send_file(self.server.rrd(view), f"{view.log_id}.rrd")

    def _send_file(self, path: Path, name: str) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(path.stat().st_size))
        self.send_header("Content-Disposition", f'attachment; filename="{name}"')
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if self.command != "HEAD":
            with open(path, "rb") as f:
                shutil.copyfileobj(f, self.wfile)
