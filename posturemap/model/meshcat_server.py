"""``python -m posturemap.model.meshcat_server --host ADDRESS``: meshcat's server, listening on one address.

meshcat 0.3's own server (``meshcat-server``) binds its ZeroMQ socket to loopback but serves the web page
on every interface (``0.0.0.0`` and ``[::]``), so anyone on the network could watch (and drive) the
viewer. This runs the same server with both sockets on ``--host`` (default loopback ``127.0.0.1``) and
prints ``zmq_url=...`` and ``web_url=...`` as meshcat's does (:func:`posturemap.model.viewer.start_meshcat_server`).

``--exit-with-stdin``: the server exits as soon as its standard input closes.  The viewer starts it with a
pipe on stdin that only the viewer's process holds, so whatever ends that process -- ``close()``, Ctrl-C,
SIGTERM, SIGHUP (the terminal closed) or SIGKILL -- the kernel closes the pipe and the server goes with it,
never left listening on its ports.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import warnings

import tornado.web

LOOPBACK = "127.0.0.1"


def _exit_when_stdin_closes() -> None:
    """Block on stdin; at its end (the parent closed the pipe or died) end the process at once."""
    try:
        while sys.stdin.buffer.read(1 << 16):
            pass
    except (OSError, ValueError):
        pass
    os._exit(0)            # from this thread: the server's event loop never returns on its own


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m posturemap.model.meshcat_server", description=__doc__)
    ap.add_argument("--host", default=LOOPBACK, help="address to listen on (default: loopback 127.0.0.1)")
    ap.add_argument("--exit-with-stdin", action="store_true",
                    help="exit when standard input closes (the process that started the server ended)")
    args = ap.parse_args(argv)
    if args.exit_with_stdin:
        threading.Thread(target=_exit_when_stdin_closes, name="exit with stdin", daemon=True).start()
    listen = tornado.web.Application.listen

    def listen_on_host(self, port, address=args.host, **kwargs):     # meshcat calls listen(port): no address
        return listen(self, port, address=address, **kwargs)
    tornado.web.Application.listen = listen_on_host
    with warnings.catch_warnings():     # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
        warnings.simplefilter("ignore", DeprecationWarning)
        from meshcat.servers.zmqserver import ZMQWebSocketBridge
    bridge = ZMQWebSocketBridge(host=args.host)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
