"""The REST API in a process of its own, serving the daemon's controller over a socket pair: the map, and its names.

Why a process: in one process every HTTP request's Python work (routing, pydantic, JSON) holds the GIL that the
control core needs to answer a STATE, and at 200 requests/s that is where the core's late SETPOINTs came from
(bench/loop.py, docs/performance.md "Control loop"). The HTTP process has a GIL of its own; for each request the
daemon only sends a snapshot's encoded state or runs a command, tens of microseconds. It has a memory of its own
too, and imports neither numba nor the compiled solvers (the kinematics endpoints are calls to the daemon) nor
numpy: everything on the channel is plain data in mm/deg.

The parts, one module each:

- `service.commands`: the commands, each declared once (name, request and result types, refusals, scope, route);
- `service.api.contract`: the plain-data API the routes use, and its `Refusal`;
- `service.api.wire`: framing, the message dataclasses, the calls, the version hello;
- `service.api.replies`: the requests awaiting their replies, and exceptions across the boundary;
- `service.api.snapshots`: the snapshot channel, state reads answered on the control core's loop;
- `service.api.client`: `RemoteController`, in the HTTP process: the `DaemonAPI` the routes use;
- `service.api.serving`: the app in uvicorn, as both the HTTP process and the daemon's inline mode run it;
- `service.api.worker`: the HTTP process's entry point, ``python -m service.api.worker FD SNAPSHOT_FD``.

In the daemon, and not in this package (they load numpy and the kinematics): `service.daemon.local` (`LocalAPI`,
the plain-data API and the commands on the controller, answering the calls), `service.daemon.refusals` (which
`Refusal` each of the controller's, planner's and kinematics' errors is) and `service.daemon.http_process`
(`HttpProcess`: spawn, answer calls, ping, restart with backoff, end).

The HTTP process ignores SIGINT and SIGTERM: the daemon decides the order of shutdown (drives off first) and ends
it by closing the socket. If the daemon dies, the socket closes too and the HTTP process exits.
"""

from __future__ import annotations

from service.api.client import RemoteController
from service.api.serving import QuietServer, bound_port, build_server, start_serving
from service.api.snapshots import SnapshotReader, SnapshotServer, SnapshotSource
from service.api.wire import WorkerConfig, WorkerSetup, pack_exception, read_message, send_message, unpack_exception

__all__ = [
    "QuietServer",
    "RemoteController",
    "SnapshotReader",
    "SnapshotServer",
    "SnapshotSource",
    "WorkerConfig",
    "WorkerSetup",
    "bound_port",
    "build_server",
    "pack_exception",
    "read_message",
    "send_message",
    "start_serving",
    "unpack_exception",
]
