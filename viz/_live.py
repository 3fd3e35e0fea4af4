"""``niswarm view DIR``: serve a run live with viser (time slider, play/pause, a toggle per group)."""

from __future__ import annotations

import contextlib
import errno
import io
import socket
import sys
import threading
from typing import Any

import numpy as np

from ._recording import Recording, resample
from ._scene import CAMERA_FOV, layout_for
from ._viser_replay import populate_scene, pose_frame

__all__ = ["LiveViewer", "binds_every_interface", "check_address", "serve_live"]

_SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
_WILDCARDS = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}


def _url_host(host: str) -> str:
    """The host part of a URL: IPv6 in brackets; a wildcard as this machine's loopback."""
    host = _WILDCARDS.get(host, host)
    return f"[{host}]" if ":" in host else host


def binds_every_interface(host: str) -> bool:
    """Whether ``host`` is a wildcard address (reachable from every network interface)."""
    return host in _WILDCARDS


def check_address(host: str, port: int) -> None:
    """Raise OSError naming ``host:port`` when it cannot be bound (busy, unknown host, no
    permission); port 0 asks for any free port.  viser itself would silently move to the
    next free port, so a busy port is caught here first."""
    if not 0 <= port <= 65535:
        raise OSError(f"port must be in 0..65535 (got {port})")
    where = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise OSError(f"cannot serve on {where}: unknown host {host!r} ({exc})") from None
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does
        try:
            probe.bind(address)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise OSError(f"port {port} on {host} is busy (another program listens "
                              "there): choose another with --port, or --port 0 for any "
                              "free port") from None
            raise OSError(f"cannot serve on {where}: {exc.strerror or exc}") from None


class LiveViewer:
    """Runtime state of a live viewer (mutable, one per server; not a record).

    The time slider is the single source of the shown frame: playing advances it,
    dragging it seeks. Frames are the recording resampled at ``fps`` (≤ 50).
    """

    def __init__(self, recording: Recording, *, host: str = "127.0.0.1", port: int = 8080, fps: float = 30.0) -> None:
        import viser

        self.recording = recording
        self.frames = resample(recording, fps=fps)
        self._lock = threading.RLock()
        self.frame = 0
        layout = layout_for(recording)
        check_address(host, port)
        self.host = host
        with contextlib.redirect_stdout(io.StringIO()):  # we print our own one-line URL
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if port and self.server.get_port() != port:  # taken between the check and the bind
            self.close()
            raise OSError(f"port {port} on {host} is busy: choose another with --port")
        self.server.initial_camera.position = tuple(layout.camera)
        self.server.initial_camera.look_at = tuple(layout.look_at)
        self.server.initial_camera.fov = CAMERA_FOV
        self.server.gui.set_panel_label(f"niswarm · {recording.title}")
        self.handles = populate_scene(self.server.scene, recording, layout, self.frames)
        self._build_gui()
        self.show_frame(0)

    @property
    def url(self) -> str:
        """http://host:port of the running server (IPv6 hosts in brackets; for a wildcard
        bind, this machine's loopback address)."""
        return f"http://{_url_host(self.host)}:{self.server.get_port()}"

    def _build_gui(self) -> None:
        gui, t = self.server.gui, self.frames.t
        self.slider = gui.add_slider("time [s]", min=float(t[0]), max=float(t[-1]), step=1.0 / self.frames.fps,
                                     initial_value=float(t[0]))
        self.slider.on_update(lambda _: self.show_frame(self.frame_at(float(self.slider.value))))
        self.play_button = gui.add_button("pause")
        self.play_button.on_click(lambda _: self.set_playing(not self.playing))
        self.playing_state = True
        self.speed = gui.add_dropdown("speed", _SPEEDS, initial_value="1x")
        self.loop = gui.add_checkbox("loop", initial_value=True)
        self.group_toggles: list[Any] = []
        with gui.add_folder("groups"):
            for g, name in enumerate(self.recording.group_names):
                box = gui.add_checkbox(name, initial_value=True)
                box.on_update(lambda _, g=g, box=box: self.set_group_visible(g, bool(box.value)))
                self.group_toggles.append(box)

    @property
    def playing(self) -> bool:
        """Whether ``step`` advances the time."""
        return self.playing_state

    def set_playing(self, playing: bool) -> None:
        """Play or pause; the button's label names the action it would take."""
        self.playing_state = playing
        self.play_button.label = "pause" if playing else "play"

    def frame_at(self, t: float) -> int:
        """Index of the frame nearest to time ``t`` [s]."""
        return int(np.clip(np.searchsorted(self.frames.t, t - 0.5 / self.frames.fps), 0, self.frames.t.shape[0] - 1))

    def show_frame(self, k: int) -> None:
        """Pose every node at frame k."""
        with self._lock, self.server.atomic():
            self.frame = k
            pose_frame(self.handles, self.recording, self.frames, k)

    def seek(self, t: float) -> None:
        """Move the slider (and so the scene) to time ``t`` [s]."""
        self.slider.value = float(self.frames.t[self.frame_at(t)])

    def set_group_visible(self, g: int, visible: bool) -> None:
        """Show or hide group g's drones, trails and formation centre."""
        self.handles.groups[g].visible = visible
        if bool(self.group_toggles[g].value) != visible:
            self.group_toggles[g].value = visible

    def step(self) -> None:
        """Advance one frame when playing; wrap to the start when looping, else pause at the end."""
        if not self.playing:
            return
        last = self.frames.t.shape[0] - 1
        if self.frame >= last:
            if not self.loop.value:
                self.set_playing(False)
                return
            nxt = 0
        else:
            nxt = self.frame + 1
        self.slider.value = float(self.frames.t[nxt])

    def run(self, stop: threading.Event) -> None:
        """Play until ``stop`` is set, one frame per 1/(fps·speed) seconds."""
        while not stop.is_set():
            self.step()
            stop.wait(1.0 / (self.frames.fps * float(str(self.speed.value).rstrip("x"))))

    def close(self) -> None:
        """Stop the server."""
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


def serve_live(
    recording: Recording, *, host: str = "127.0.0.1", port: int = 8080, fps: float = 30.0,
    stop: threading.Event | None = None,
) -> None:
    """Serve ``recording`` with viser at http://host:port until Ctrl-C (or ``stop`` is set).

    The page has a time slider, play/pause, playback speed, loop and one visibility
    toggle per group. host defaults to 127.0.0.1 (this machine only); a wildcard host
    (0.0.0.0, ::) serves every network interface and prints a warning.

    Raises:
        OSError: when ``host:port`` cannot be bound (busy port, unknown host).
    """
    viewer = LiveViewer(recording, host=host, port=port, fps=fps)
    if binds_every_interface(host):
        print(f"niswarm view: warning: --host {host or '0.0.0.0'} serves every network "
              f"interface: anyone who can reach this machine on port "
              f"{viewer.server.get_port()} can watch this run", file=sys.stderr, flush=True)
    print(f"niswarm view: {recording.title} at {viewer.url} (Ctrl-C to stop)", flush=True)
    stop = threading.Event() if stop is None else stop
    try:
        viewer.run(stop)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()


