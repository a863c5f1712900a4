"""The CLI client commands against a real daemon: same server fixture as the API tests, real urllib requests.

`run()` blocks (urllib), and the server runs in this test's event loop, so each command runs in its own thread
that the test joins; the loop keeps serving meanwhile.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import socket
import threading
from pathlib import Path

import pytest

from service import client
from tests.api.conftest import Daemon, wait_for

COMMAND_TIMEOUT_S = 30.0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod")
    client.add_parsers(p.add_subparsers(dest="command", required=True))
    return p


async def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """Parse `argv` as the CLI would and run it off the event loop; returns (exit code, stdout, stderr)."""
    args = parser().parse_args(argv)
    out, err = io.StringIO(), io.StringIO()
    codes: list[int] = []
    thread = threading.Thread(target=lambda: codes.append(client.run(args, out=out, err=err)), name="cli-client")
    thread.start()
    try:
        async with asyncio.timeout(COMMAND_TIMEOUT_S):
            while thread.is_alive():
                await asyncio.sleep(0.01)
    finally:
        thread.join(COMMAND_TIMEOUT_S)
    assert codes, "client.run raised instead of returning an exit code"
    return codes[0], out.getvalue(), err.getvalue()


async def test_state_prints_the_daemon_state_as_json(daemon: Daemon) -> None:
    code, out, err = await run_cli(["state", "--url", daemon.url])
    assert code == 0, err
    state = json.loads(out)
    assert state["mode"] == "disabled"
    assert state["link"]["connected"] is True


async def test_move_enable_stop_disable_reset(daemon: Daemon) -> None:
    home = (await daemon.client.get("/v1/geometry")).json()["home"]
    xyzrpy = [str(home[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")]

    code, _, err = await run_cli(["move", *xyzrpy, "--url", daemon.url])
    assert code == client.EXIT_REFUSED
    assert "409" in err and "enable" in err.lower()

    code, out, err = await run_cli(["enable", "--url", daemon.url])
    assert (code, out.strip()) == (0, "mode: enabled"), err

    target = [str(home["x"] + 6.0), str(home["y"]), str(home["z"] - 2.0), "0", "-2.5", "3"]
    code, out, err = await run_cli(["move", *target, "--duration", "0.6", "--url", daemon.url])
    assert code == 0, err
    assert "accepted" in out and "0.600 s" in out
    goal = {"x": home["x"] + 6.0, "y": home["y"], "z": home["z"] - 2.0, "roll": 0.0, "pitch": -2.5, "yaw": 3.0}

    async def arrived() -> bool:
        pose = (await daemon.client.get("/v1/pose")).json()["pose"]
        return all(abs(pose[k] - goal[k]) < 0.5 for k in ("x", "y", "z")) and all(
            abs(pose[k] - goal[k]) < 0.1 for k in ("roll", "pitch", "yaw")
        )

    await wait_for(arrived, timeout=30.0, what="the move command's goal is reached")

    code, out, err = await run_cli(["move", "0", "-3", "0", "0", "0", "0", "--relative", "--url", daemon.url])
    assert code == 0, err
    code, out, err = await run_cli(["stop", "--url", daemon.url])
    assert code == 0, err
    assert out.startswith("mode: ")
    code, out, err = await run_cli(["disable", "--url", daemon.url])
    assert (code, out.strip()) == (0, "mode: disabled"), err
    code, out, err = await run_cli(["reset", "--url", daemon.url])
    assert (code, out.strip()) == (0, "mode: disabled"), err
    code, _, err = await run_cli(["stop", "--url", daemon.url])
    assert code == client.EXIT_REFUSED and "not enabled" in err.lower().replace("_", " ")


async def test_refusals_print_the_servers_reason(daemon: Daemon) -> None:
    home = (await daemon.client.get("/v1/geometry")).json()["home"]
    assert (await run_cli(["enable", "--url", daemon.url]))[0] == 0
    far = [str(home["x"]), str(home["y"]), str(home["z"] + 150.0), "0", "0", "0"]
    code, out, err = await run_cli(["move", *far, "--url", daemon.url])
    assert code == client.EXIT_REFUSED
    assert out == ""
    assert "422" in err and "arm " in err
    here = [str(home[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")]
    code, _, err = await run_cli(["move", *here, "--duration", "-1", "--url", daemon.url])
    assert code == client.EXIT_REFUSED
    assert "duration" in err


async def test_token_is_sent_when_given(daemon_with_token: Daemon) -> None:
    url = daemon_with_token.url
    code, _, err = await run_cli(["enable", "--url", url])
    assert code == client.EXIT_REFUSED and "401" in err and "Bearer" in err
    code, out, err = await run_cli(["enable", "--url", url, "--token", "not-it"])
    assert code == client.EXIT_REFUSED
    code, out, err = await run_cli(["enable", "--url", url, "--token", str(daemon_with_token.token)])
    assert (code, out.strip()) == (0, "mode: enabled"), err


async def test_the_token_can_come_from_a_file_or_the_environment(
        daemon_with_token: Daemon, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    url, token = daemon_with_token.url, str(daemon_with_token.token)
    path = tmp_path / "token"
    path.write_text(token + "\n")
    code, out, err = await run_cli(["enable", "--url", url, "--token-file", str(path)])
    assert (code, out.strip()) == (0, "mode: enabled"), err
    code, _, err = await run_cli(["disable", "--url", url, "--token-file", str(path) + ".missing"])
    assert code == client.EXIT_REFUSED and "cannot read the token file" in err
    monkeypatch.setenv(client.TOKEN_ENV, token)
    code, out, err = await run_cli(["disable", "--url", url])
    assert (code, out.strip()) == (0, "mode: disabled"), err
    # A flag wins over the environment.
    code, _, err = await run_cli(["enable", "--url", url, "--token", "not-it-either-not-it"])
    assert code == client.EXIT_REFUSED and "401" in err


async def test_no_daemon_is_exit_2_with_a_clear_message() -> None:
    # A port that was free a moment ago: nothing listens there, so the connection is refused.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    code, out, err = await run_cli(["state", "--url", url])
    assert code == client.EXIT_UNREACHABLE
    assert out == ""
    assert f"cannot reach the daemon at {url}" in err


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "ten"])
def test_move_refuses_non_finite_numbers_before_sending(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parser().parse_args(["move", "0", "0", bad, "0", "0", "0"])
    assert exc.value.code == 2
    assert "Z" in capsys.readouterr().err


def test_parsers_default_to_the_local_daemon() -> None:
    args = parser().parse_args(["move", "1", "-2", "150", "0", "0", "-5"])
    assert (args.url, args.token, args.duration, args.relative) == (client.DEFAULT_URL, None, None, False)
    assert (args.x, args.y, args.z, args.yaw) == (1.0, -2.0, 150.0, -5.0)
    assert client.DEFAULT_URL == "http://127.0.0.1:8000"
