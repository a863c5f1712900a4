"""`loop.core_cpu`: the control core and the main thread pinned to one CPU and nothing else (not the worker threads,
not the REST API's process), and a CPU the process may not use a warning with no pinning.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

from service.sim import TcpSimulator
from tests.deploy.systemd import Served, child_pids, eventually


def _cpus_allowed(task: Path) -> set[int]:
    """The CPUs a thread or process may run on, from /proc (`Cpus_allowed_list`: "0-1,3")."""
    line = next(li for li in (task / "status").read_text().splitlines() if li.startswith("Cpus_allowed_list:"))
    cpus: set[int] = set()
    for part in line.split(":", 1)[1].strip().split(","):
        first, _, last = part.partition("-")
        cpus.update(range(int(first), int(last or first) + 1))
    return cpus


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to tell pinned from not")
def test_core_cpu_pins_the_core_and_the_main_thread_and_nothing_else(
    serve: Callable[..., Served], sim: TcpSimulator, tmp_path: Path
) -> None:
    every = set(os.sched_getaffinity(0))
    cpu = max(every)
    config = tmp_path / "pinned.toml"
    config.write_text(f"[loop]\ncore_cpu = {cpu}\n")
    d = serve("--config", str(config), link=sim.url)
    d.ready()
    tasks = Path(f"/proc/{d.proc.pid}/task")
    main = tasks / str(d.proc.pid)
    eventually(lambda: _cpus_allowed(main) == {cpu} or None, 10.0, "the main thread pinned")
    threads = {int(t.name): _cpus_allowed(t) for t in tasks.iterdir() if t.name != str(d.proc.pid)}
    # The control core alone: the worker threads it starts (to open the link, to plan) get every CPU back.
    assert sum(cpus == {cpu} for cpus in threads.values()) == 1, threads
    assert any(cpus == every for cpus in threads.values()), threads  # Zenoh's, started before the pinning
    (worker,) = child_pids(d.proc.pid)
    assert _cpus_allowed(Path(f"/proc/{worker}")) == every  # the REST API's process
    assert d.state()["link"]["connected"] is True

    # A CPU this process may not use (here from the benchmark's override): a warning naming it, and no pinning.
    bad = serve(link=sim.url, env={"HEXAPOD_CORE_CPU": str(max(every) + 64)})
    bad.ready()
    eventually(lambda: "the main thread is not pinned" in bad.stderr() or None, 10.0, "the warning")
    assert "the control core is not pinned" in bad.stderr()
    assert _cpus_allowed(Path(f"/proc/{bad.proc.pid}")) == every
