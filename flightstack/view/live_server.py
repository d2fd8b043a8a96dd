"""meshcat's server (ZeroMQ in, WebSocket and the viewer's files out), bound to 127.0.0.1.

meshcat's own ``meshcat-server`` binds its web port on every interface (tornado's default);
this runs the same bridge with the web port on the loopback interface only, as the ZeroMQ port
already is.  Prints ``zmq_url=...`` and ``web_url=...`` like meshcat-server, then serves until
killed.  Run: ``python -m flightstack.view.live_server``.
"""

from __future__ import annotations

import sys
from typing import Any

LOOPBACK = "127.0.0.1"


def _bridge_class() -> Any:
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self) -> Any:
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=LOOPBACK, **kw)
            return app

    return LoopbackBridge


def main() -> int:
    bridge = _bridge_class()(host=LOOPBACK)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
