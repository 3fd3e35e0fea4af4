"""``niswarm view`` addresses: a busy port is an error naming it, a wildcard host warns,
an IPv6 host gets a bracketed URL; ``view --help`` and ``replay --help`` show defaults."""

from __future__ import annotations

import socket
import threading
import urllib.request
from pathlib import Path

import pytest
from viz_fixtures import quad_run  # noqa: F401

from niswarm.orchestrator.cli import main
from niswarm.viz import LiveViewer, load_recording, serve_live


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


def test_busy_port_is_an_error_naming_it(quad_run: Path, capsys) -> None:  # noqa: F811
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        code = main(["view", str(quad_run), "--port", str(port)])
    err = capsys.readouterr().err
    assert code == 1
    assert f"port {port} on 127.0.0.1 is busy" in err and "Traceback" not in err


def test_unknown_host_is_an_error(quad_run: Path, capsys) -> None:  # noqa: F811
    assert main(["view", str(quad_run), "--host", "no-such-host.invalid", "--port", "0"]) == 1
    assert "unknown host 'no-such-host.invalid'" in capsys.readouterr().err


def test_wildcard_host_warns_and_prints_a_loopback_url(quad_run: Path, capsys) -> None:  # noqa: F811
    stop = threading.Event()
    stop.set()  # serve, print, and stop at once
    serve_live(load_recording(quad_run), host="0.0.0.0", port=0, fps=5.0, stop=stop)
    out = capsys.readouterr()
    assert "warning: --host 0.0.0.0 serves every network interface" in out.err
    assert " at http://127.0.0.1:" in out.out


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="this machine has no IPv6 loopback")
def test_ipv6_host_gets_a_bracketed_url_that_serves(quad_run: Path) -> None:  # noqa: F811
    viewer = LiveViewer(load_recording(quad_run), host="::1", port=0, fps=5.0)
    try:
        assert viewer.url.startswith("http://[::1]:")
        port = int(viewer.url.rsplit(":", 1)[1])
        assert port > 0
        with urllib.request.urlopen(viewer.url, timeout=10) as resp:
            assert resp.status == 200
    finally:
        viewer.close()


@pytest.mark.parametrize(("command", "defaults"), [
    ("view", ["default 8080", "default 127.0.0.1", "default 30"]),
    ("replay", ["default viser", "default DIR/replay-<backend>.html", "default 30"]),
])
def test_help_shows_defaults(command: str, defaults: list[str], capsys) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for default in defaults:
        assert default in text
