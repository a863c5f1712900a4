"""The fixtures of the `hexapod serve` tests (tests/deploy/systemd.py): `serve` starts the daemon as systemd would,
`sim` is the simulated STM32 it links to over TCP."""

from tests.deploy.systemd import serve as serve
from tests.deploy.systemd import sim as sim
