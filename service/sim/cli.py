"""`hexapod sim`: run the simulated STM32 on a TCP port or a pty until SIGINT/SIGTERM.

    hexapod sim --listen 127.0.0.1:5555 [--rate HZ] [--codec binary|text] [--seed N]
    hexapod sim --pty

On start it prints one line on stdout, where to connect: ``socket://HOST:PORT`` (the daemon's link URL) or the
pty's slave path, so a script can read it (``--listen 127.0.0.1:0`` picks a free port).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from service.calibration import Calibration, CalibrationError
from service.sim.device import RATE_RANGE_HZ
from service.sim.frontends import PtySimulator, TcpSimulator
from service.sim.runner import SimulatorError

__all__ = ["add_parser", "main", "run"]


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port must be an integer, got {port!r}") from None
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"port must be in 0..65535, got {number}")
    return host.strip("[]"), number


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"rate must be a number of Hz, got {text!r}") from None
    lo, hi = RATE_RANGE_HZ
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"rate must be in [{lo}, {hi}] Hz, got {value:g}")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the `sim` options to `parser` (shared by `add_parser` and the stand-alone `main`)."""
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--listen", type=_host_port, metavar="HOST:PORT",
                       help="serve the device on a TCP socket (the daemon connects with socket://HOST:PORT)")
    where.add_argument("--pty", action="store_true",
                       help="serve the device on a pseudo-terminal; prints its path")
    parser.add_argument("--rate", type=_rate, metavar="HZ", default=None,
                        help="fixed STATE rate, whatever CONFIG asks (default: the rate CONFIG sets)")
    parser.add_argument("--codec", choices=("binary", "text"), default="binary",
                        help="wire mode (default binary)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the ADC noise and fault injection")
    parser.add_argument("--calibration", type=Path, metavar="FILE", default=None,
                        help="TOML file of the pots' true offsets and gains (default: the shipped one)")
    parser.set_defaults(handler=run)


def add_parser(subparsers: Any) -> None:
    """Register the ``sim`` subcommand on an ``ArgumentParser.add_subparsers()`` object.

    The parsed namespace carries ``handler=run``; call ``args.handler(args)``.
    """
    parser = subparsers.add_parser(
        "sim", help="run the simulated STM32 (TCP or pty)", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    configure(parser)


def run(args: argparse.Namespace) -> int:
    """Run the simulator until SIGINT or SIGTERM, then stop it cleanly. Returns the exit status.

    Must be called from the main thread (it installs the signal handlers).
    """
    try:
        calibration = Calibration.from_toml(args.calibration) if args.calibration else None
    except CalibrationError as exc:
        print(f"hexapod sim: {exc}", file=sys.stderr)
        return 2
    options: dict[str, Any] = {"rate_hz": args.rate, "codec": args.codec, "seed": args.seed,
                               "calibration": calibration}
    sim: PtySimulator | TcpSimulator
    if args.pty:
        sim = PtySimulator(**options)
    else:
        host, port = args.listen
        sim = TcpSimulator(host, port, **options)

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            sim.start()
        except OSError as exc:
            where = "a pty" if args.pty else "{}:{}".format(*args.listen)
            print(f"hexapod sim: cannot open {where}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        print(sim.port if isinstance(sim, PtySimulator) else sim.url, flush=True)
        # Wake now and then: a signal handler runs between bytecodes of the main thread, not inside wait().
        while not stop.wait(0.2):
            if not sim.running:
                break
        try:
            sim.stop()
        except SimulatorError as exc:
            print(f"hexapod sim: {exc}", file=sys.stderr)
            return 1
        return 0
    finally:
        sim.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m service.sim.cli --listen 127.0.0.1:5555``."""
    parser = argparse.ArgumentParser(prog="hexapod sim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    configure(parser)
    args = parser.parse_args(argv)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
