"""``warpose view``: an interactive 3D view of results in the browser, until Ctrl-C."""

from __future__ import annotations

import argparse
import time
import webbrowser
from pathlib import Path

from ..view import DEFAULT_PORT, serve
from .common import EXIT_OK, Reporter, positive_int

NAME = "view"


def port_number(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {s!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0 to 65535 (0: any free port), got {v}")
    return v


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    v = sub.add_parser(NAME, help="interactive 3D view of results in the browser (cloud, capsules, joint names, frames)",
                       formatter_class=fmt,
                       description="Serve an interactive 3D view (viser, in the browser) of a result: its cloud, the fitted "
                       "capsules coloured by side (left blue, right red), the joint names and the runner-up hypotheses where "
                       "the result holds them. A folder of *_result.json or a .jsonl file (one result per line) is a sequence, "
                       "with a frame slider. Runs until Ctrl-C.")
    v.add_argument("target", help="a result JSON, a folder of *_result.json (frames in name order) or a .jsonl track")
    v.add_argument("--cloud", nargs="+", type=Path, default=None,
                   help="cloud files to show (one for all frames, or one per frame) instead of each result's source")
    v.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (0.0.0.0 for every interface: a warning, as every machine that reaches this "
                   "one then sees the view, with no password)")
    v.add_argument("--port", type=port_number, default=None,
                   help=f"port to serve on, refused if it is taken; 0: any free port (default: {DEFAULT_PORT}, or the next "
                   "free one)")
    v.add_argument("--max-points", type=positive_int(1), default=100000, help="most cloud points shown per frame")
    v.add_argument("--open", action="store_true", help="open the page in the default web browser")
    v.add_argument("--quiet", action="store_true", help="no messages on stderr")
    return v


def run(args, rep: Reporter) -> int:
    viewer = serve(args.target, host=args.host, port=args.port, clouds=args.cloud, max_points=args.max_points,
                   log=lambda msg: rep.info(f"warpose: note: {msg}"))  # warnings: one line each (cli.main)
    n = len(viewer.frames)
    try:  # from the first line on, Ctrl-C stops the server (exit 0)
        print(f"warpose view: {viewer.url} ({n} frame{'s' if n != 1 else ''}; Ctrl-C to stop)", flush=True)
        if args.open:
            webbrowser.open(viewer.url)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        rep.info("warpose view: stopped")
    finally:
        viewer.stop()
    return EXIT_OK
