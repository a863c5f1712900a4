"""`hexapod serve`'s lifetime: the `Daemon` starts the parts, runs them, and stops them in a safe order.

Start-up never moves the robot: the controller connects and reports `disabled`; only POST /v1/enable powers the
drives. Shutdown (SIGTERM, SIGINT) disables the drives first, then stops HTTP, closes Zenoh and the link. A second
SIGINT forces exit. SIGHUP re-reads the configuration file and applies its safe parts (motion limits, log level)
without dropping the link; everything else needs a restart, and the log says which keys were ignored.

This module is the only one that owns signals and the process's lifetime (uvicorn's own handlers are switched off).

The control core runs on a thread of its own with its own event loop, the GIL switch interval cut to 0.5 ms, and
optionally SCHED_FIFO for that thread (`service.daemon.knobs`); the REST API runs in a process of its own
(`service.daemon.http_process`), so that HTTP requests do not hold this process's GIL. Measured in bench/loop.py,
reasons and figures in docs/performance.md ("Control loop"). Zenoh and signals stay on the main thread's loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from service.access import HttpAccess, resolve_access
from service.api.wire import WorkerConfig
from service.bus import StateBus, attach, open_session, zenoh_config
from service.config import DaemonConfig, load_config
from service.controller import Controller, pin_thread
from service.daemon.http_process import HttpProcess
from service.daemon.knobs import core_cpu, core_fifo_priority, core_layout, http_in_process
from service.daemon.parts import build_controller, limits_from_config
from service.logs import setup_logging
from service.metrics import Metrics
from service.model import Event, EventKind, Mode
from service.sdnotify import Notifier, watchdog_interval
from service.sim import PtySimulator

if TYPE_CHECKING:
    # FastAPI and uvicorn load only for HEXAPOD_HTTP=inline: the daemon's REST API runs in a process of its own.
    from service.api.serving import QuietServer

__all__ = ["Daemon", "run_daemon"]

log = logging.getLogger("hexapod")


def _freeze_heap() -> None:
    """Exclude every object alive now from the garbage collector's full collections.

    The modules a daemon imports (numpy, scipy, numba, pydantic, FastAPI, Zenoh) leave ~160 000 objects that
    live as long as the process; a full collection walks all of them and held the control core for ~100 ms
    (bench/loop.py: compute max 60–105 ms, a stale-MCU fault at 500 Hz), longer than the 50 ms stale timeout.
    Frozen, they are never walked again, and a full collection costs what the objects made since cost.
    """
    gc.freeze()


def _version() -> str:
    try:
        return version("hexapod")
    except PackageNotFoundError:
        return "0+unknown"


@dataclass
class Daemon:
    """All the running parts of one `hexapod serve`. `run()` until `stop()` (or a signal)."""

    config: DaemonConfig
    config_path: str | None = None
    # Who the REST API answers (the tokens read from their sources); None: resolved from `config` at start.
    access: HttpAccess | None = None
    notifier: Notifier = field(default_factory=Notifier.from_environment)
    sim: PtySimulator | None = None
    controller: Controller | None = None
    server: QuietServer | None = None
    http: HttpProcess | None = None
    bus: StateBus | None = None
    zenoh_session: Any = None
    metrics: Metrics | None = None
    _stop: asyncio.Event = field(default_factory=asyncio.Event)
    _force: bool = False
    _reload: asyncio.Future[None] | None = None
    _cleanups: list[Callable[[], None]] = field(default_factory=list)

    @property
    def http_port(self) -> int | None:
        """The port the REST API listens on (useful with port 0), once it listens."""
        if self.http is not None:
            return self.http.port
        if self.server is None:
            return None
        from service.api.serving import bound_port

        return bound_port(self.server)

    def stop(self) -> None:
        self._stop.set()

    async def run(self) -> None:
        cfg = self.config
        url = cfg.link.url
        if url.startswith("sim://"):
            # The built-in simulated STM32, on a real pty: the daemon talks to it exactly as to hardware.
            self.sim = PtySimulator(codec=cfg.link.codec).start()
            url = self.sim.port
            log.info("simulated STM32 on %s", url)
        try:
            await self._run(url)
        finally:
            await self._shutdown()

    async def _run(self, url: str) -> None:
        cfg = self.config
        self.controller = controller = build_controller(cfg, cfg.link.url if self.sim is None else url)
        controller.url = url
        # Gauges and totals are read at each scrape; only what counts ticks is fed on every tick.
        self.metrics = metrics = Metrics(robot=cfg.robot, version=_version(), source=controller.snapshot)
        self._cleanups.append(controller.add_listener(on_state=metrics.observe_tick,
                                                      on_event=metrics.observe_event))
        controller.add_latency_observer(metrics.observe_response_latency)

        main_loop = asyncio.get_running_loop()
        ready_sent = False

        def status_on_mode_change(event: Event) -> None:
            # systemctl status shows the mode as it changes, not only at the next watchdog ping (or never,
            # without WatchdogSec). Events come from the core's thread: the notifier is used from this one only.
            if event.kind is EventKind.MODE and ready_sent:  # before READY, READY's own STATUS says it
                with contextlib.suppress(RuntimeError):  # the main loop is already closed at shutdown
                    main_loop.call_soon_threadsafe(self.notifier.status, f"mode {event.data.get('mode')}")

        self._cleanups.append(controller.add_listener(on_event=status_on_mode_change))

        if cfg.zenoh.enabled:
            self.zenoh_session = open_session(
                zenoh_config(
                    mode=cfg.zenoh.mode,
                    listen=cfg.zenoh.listen,
                    connect=cfg.zenoh.connect,
                    multicast_scouting=cfg.zenoh.multicast_scouting,
                )
            )
            self.bus = StateBus(self.zenoh_session, cfg.robot, decimation=cfg.zenoh.state_decimation).start()
            self._cleanups.append(attach(self.bus, controller))

        access = self.access if self.access is not None else resolve_access(cfg.http)
        for warning in access.warnings:  # at every start, and in GET /v1/state
            log.warning("%s", warning)
        own_thread, switch_interval = core_layout()
        http_process = http_in_process()
        if switch_interval is not None:
            sys.setswitchinterval(switch_interval)
        # The environment variable is the benchmark's override; the configuration is the setting.
        fifo = core_fifo_priority() or cfg.loop.realtime_priority or None
        cpu = core_cpu(cfg.loop.core_cpu)
        # For the REST API's process, whichever thread starts it (a restart comes from the pinned main thread).
        http_cpus = frozenset(os.sched_getaffinity(0)) if cpu is not None else None
        _freeze_heap()
        await controller.start(own_thread=own_thread, fifo_priority=fifo if own_thread else None, cpu=cpu)
        log.info("control core on %s (GIL switch interval %.2f ms); REST API %s",
                 "its own thread" if own_thread else "the main event loop", sys.getswitchinterval() * 1e3,
                 "in a process of its own" if http_process else "on the main event loop")
        server_task: asyncio.Task[None] | None = None
        try:
            if http_process:
                self.http = HttpProcess(
                    # The tokens go in `access` alone, not in the WorkerSetup too.
                    WorkerConfig(host=cfg.http.host, port=cfg.http.port, token=None,
                                 robot=cfg.robot, geometry=controller.geometry, log_level=cfg.log.level,
                                 log_format=cfg.log.format, cpus=http_cpus),
                    controller, metrics.render_async, access=access,
                )
                await self.http.start()
            else:
                server_task = await self._start_inline_http(controller, metrics, access)
            log.info("REST API on http://%s:%s  (robot %r, link %s)", cfg.http.host, self.http_port, cfg.robot,
                     cfg.link.url)
            # READY once HTTP listens and the link state is known: connected, or retrying after a first attempt.
            await self._wait_link_known(controller)
            self.notifier.ready(status=f"mode {controller.mode.value}")
            ready_sent = True
            _freeze_heap()  # again, with what uvicorn imported while starting
            if cpu is not None:
                # The thread that plans goals joins the core on its CPU: they take turns on the GIL anyway, and
                # a plan there runs with the interpreter's code warm in that CPU's caches (docs/performance.md).
                # Now, not earlier: Zenoh's threads and the REST API's process, started before, keep every CPU.
                pin_thread(cpu, "the main thread")
            watchdog = asyncio.create_task(self._watchdog(controller), name="sd-watchdog")
            try:
                await self._stop.wait()
            finally:
                watchdog.cancel()
        finally:
            self.notifier.stopping(status="stopping: drives off")
            # Drives off before anything else goes away.
            await controller.close()
            if self.http is not None:
                await self.http.close()
            if self.server is not None and server_task is not None:
                self.server.should_exit = True
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(server_task, timeout=5.0)

    async def _start_inline_http(
        self, controller: Controller, metrics: Metrics, access: HttpAccess
    ) -> asyncio.Task[None]:
        cfg = self.config.http
        from service.api.serving import build_server, start_serving

        self.server = server = build_server(controller, metrics.render_async, host=cfg.host, port=cfg.port,
                                            access=access)
        return await start_serving(server)

    async def _wait_link_known(self, controller: Controller, timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        while controller.mode is Mode.DISCONNECTED and time.monotonic() < deadline and not self._stop.is_set():
            await asyncio.sleep(0.02)

    async def _watchdog(self, controller: Controller) -> None:
        """WATCHDOG=1 only while the control loop is healthy: ticking, or (link down) its supervisor retrying."""
        interval = watchdog_interval()
        if interval is None:
            return
        while True:
            await asyncio.sleep(interval / 4)
            if controller.is_healthy(max_age=interval / 2):
                self.notifier.notify(WATCHDOG=1, STATUS=f"mode {controller.mode.value}")

    async def _shutdown(self) -> None:
        for cleanup in self._cleanups:
            with contextlib.suppress(Exception):
                cleanup()
        if self.bus is not None:
            self.bus.close()
        if self.zenoh_session is not None:
            with contextlib.suppress(Exception):
                self.zenoh_session.close()
        if self.sim is not None:
            self.sim.stop()

    # --- signals

    def install_signals(self, loop: asyncio.AbstractEventLoop) -> None:
        loop.add_signal_handler(signal.SIGTERM, self._on_term, signal.SIGTERM)
        loop.add_signal_handler(signal.SIGINT, self._on_term, signal.SIGINT)
        loop.add_signal_handler(signal.SIGHUP, self._on_hup)

    def _on_term(self, sig: signal.Signals) -> None:
        if self._stop.is_set() and sig is signal.SIGINT:
            log.warning("second SIGINT: exiting now")
            os._exit(130)
        log.info("%s: stopping", sig.name)
        self._stop.set()

    def _on_hup(self) -> None:
        if self.config_path is None:
            log.info("SIGHUP: no configuration file to reload")
            return
        try:
            new = load_config(self.config_path)
        except ValueError as exc:
            log.error("SIGHUP: configuration not reloaded: %s", exc)
            return
        setup_logging(new.log.level, new.log.format)
        if self.http is not None:
            self.http.set_logging(new.log.level, new.log.format)
        if self.controller is not None:
            # Applied on the core's loop: no attribute of the core is written from this thread.
            self._reload = asyncio.ensure_future(self.controller.set_limits(limits_from_config(new)))
        ignored = [k for k in ("link", "http", "loop", "zenoh", "geometry", "calibration", "robot")
                   if getattr(new, k) != getattr(self.config, k)]
        self.config = self.config.model_copy(update={"limits": new.limits, "log": new.log})
        log.info("SIGHUP: reloaded limits and log level%s",
                 f"; changes to {', '.join(ignored)} need a restart" if ignored else "")


def run_daemon(cfg: DaemonConfig, config_path: str | None = None, access: HttpAccess | None = None) -> int:
    """Run `hexapod serve` until a signal stops it; the exit status.

    Args:
        cfg: the validated configuration.
        config_path: the file it came from, re-read on SIGHUP (None: nothing to reload).
        access: the REST API's tokens and rules as `service.access.resolve_access` made them from ``cfg.http``
            (the CLI resolves them first, to refuse a bad token before anything starts); None: resolved here.
    """
    setup_logging(cfg.log.level, cfg.log.format)

    async def main() -> None:
        daemon = Daemon(cfg, config_path=config_path, access=access)
        daemon.install_signals(asyncio.get_running_loop())
        await daemon.run()

    try:
        asyncio.run(main())
    except (OSError, ValueError) as exc:
        log.error("cannot start: %s", exc)
        return 1
    return 0

