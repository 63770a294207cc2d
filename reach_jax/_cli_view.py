"""``reach-jax view``: start the interactive viewer (:mod:`reach_jax.viewer`, the ``[viewer]`` extra)."""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

from reach_jax._cli_common import CLIError
from reach_jax.viewer.query import ROBOTS


def add_parser(sub) -> None:
    v = sub.add_parser("view", help="interactive 3-D viewer in the browser: drag a target, see the posture",
                       description="Serve the viewer (viser) until Ctrl-C. Needs the [viewer] extra: "
                                   "pip install -e '.[viewer]'.")  # fmt: skip
    v.add_argument("--robot", choices=ROBOTS, default="drc-hubo",
                   help="the paper's simplified DRC-Hubo (default), or a Menagerie G1 / Apollo (meshes)")  # fmt: skip
    v.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    v.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    v.add_argument(
        "--play",
        type=pathlib.Path,
        metavar="FILE",
        help="a removal to play back in the Balance tab (from remove-obstacle --replay; same --robot)",
    )
    v.add_argument("--workspace", type=int, default=10_000, metavar="N",
                   help="targets of the workspace view (default 10000; solved when first shown)")  # fmt: skip


def view(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise CLIError(f"--port {args.port}: must be in 1–65535")
    if args.workspace < 1:
        raise CLIError(f"--workspace {args.workspace}: must be a positive number of targets")
    try:
        import viser  # noqa: F401
    except ImportError:
        raise CLIError("the viewer needs viser: pip install -e '.[viewer]'") from None
    _check_host(args.host)
    from reach_jax.viewer.app import serve

    replay = None
    if args.play is not None:
        from reach_jax.humanoid.replay import load_replay

        replay = load_replay(args.play)

    def ready(v, warm_s: float, drag_ms: float) -> None:
        shown = "localhost" if args.host in ("0.0.0.0", "::") else args.host  # every address: this one opens
        print(f"reach-jax view: http://{shown}:{v.port} (Ctrl-C to stop); the query compiled in "
              f"{warm_s:.1f} s, a drag answers in about {drag_ms:.0f} ms", flush=True)  # fmt: skip

    clean = serve(args.robot, host=args.host, port=args.port, workspace_n=args.workspace, on_ready=ready,
                  replay=replay)  # fmt: skip
    print("reach-jax view: stopped", file=sys.stderr, flush=True)
    if not clean:  # a helper is inside an XLA compile: tearing the interpreter down under it aborts the process
        sys.stdout.flush()
        os._exit(0)
    return 0


def _check_host(host: str) -> None:
    """An address this machine can listen on, checked before the compile (viser would retry 1000 ports)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
        family, _, _, _, addr = infos[0]
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind(addr)
    except OSError as e:
        raise CLIError(f"--host {host}: cannot listen there ({e.strerror or e})") from None
