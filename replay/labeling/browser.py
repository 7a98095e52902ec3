"""How the labelling page's tests and benchmark start a headless browser: Debian's Chromium.

The flags keep Chromium off the network (this machine's closed network refuses its background
connections) and out of a sandbox it cannot set up as root; each start gets a fresh profile.
"""

from __future__ import annotations

from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
