"""Self-contained viser replay: the client build shipped in the viser wheel plus one embedded recording.

A ViserServer bound to 127.0.0.1 on a free port (port 0) exists only while the
scene is recorded: ``get_scene_serializer()`` captures the static scene, then per
frame the poses and trails, with ``insert_sleep(1/fps)`` between frames, and one
``as_html()`` embeds the zstd-compressed recording into viser's single-file client.
No Draco meshes (the only asset that would reach the network).

Scene (ENU, +Z up, viser's default): quadcopter meshes posed by (w, x, y, z)
quaternions, group colours, fading trails as line segments (colours blend into the
background with age), gold stars for targets, diamonds for group formation centres,
a 1 m ground grid with 5 m sections, a camera framing every agent; viser's playback
bar gives the time readout, pause/play, scrubbing and looping.
"""

from __future__ import annotations

import contextlib
import html
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from niswarm.orchestrator.results import write_text_atomic

from ._mesh import TriMesh, diamond_mesh, quadcopter_mesh, star_mesh
from ._recording import Frames, Recording, budget_note, resample
from ._scene import CAMERA_FOV, TRAIL_SECONDS, Layout, layout_for, safe_names
from ._style import BACKGROUND_RGB, TARGET_RGB, group_hex, group_rgb

__all__ = ["write_viser_replay", "viser_html", "populate_scene", "SceneHandles", "trail_segments"]

_TRAIL_THICKNESS = 2.5  # screen pixels


@dataclass(frozen=True, slots=True, eq=False)  # holds live scene handles
class SceneHandles:
    """Handles of the animated nodes: agents (m), targets (τ), centres (p), trails (m), groups (p).

    attitude: whether the drones are posed by the recorded q (False: level).
    """

    agents: tuple[Any, ...]
    targets: tuple[Any, ...]
    centres: tuple[Any, ...]
    trails: tuple[Any, ...]
    groups: tuple[Any, ...]
    attitude: bool


def _mesh(scene: Any, name: str, mesh: TriMesh, *, color: tuple[int, int, int], opacity: float | None = None) -> Any:
    return scene.add_mesh_simple(
        name, mesh.vertices.astype(np.float32), mesh.faces, color=color, opacity=opacity,
        flat_shading=True, cast_shadow=False, receive_shadow=False,
    )


def trail_segments(
    frames: Frames, k: int, i: int, rgb: tuple[int, int, int], *, seconds: float = TRAIL_SECONDS
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Agent i's trail at frame k: (S, 2, 3) segment endpoints [m] and (S, 2, 3) colours.

    S = trail frames (at least one degenerate segment at the start); colours fade
    linearly from the group colour (newest) to the background (``seconds`` old).
    """
    n_trail = max(1, int(round(seconds * frames.fps)))
    start = max(0, k - n_trail)
    pts = frames.y[start : k + 1, i]
    if pts.shape[0] < 2:
        pts = np.repeat(frames.y[k : k + 1, i], 2, axis=0)
    seg = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
    age = (k - np.arange(start, start + seg.shape[0] + 1)) / n_trail  # per vertex, 0 = now
    fade = np.clip(1.0 - age, 0.0, 1.0)[:, None]
    colour = np.asarray(BACKGROUND_RGB) + (np.asarray(rgb) - np.asarray(BACKGROUND_RGB)) * fade
    colour = np.round(colour).astype(np.uint8)
    return seg, np.stack([colour[:-1], colour[1:]], axis=1)


def populate_scene(scene: Any, recording: Recording, layout: Layout, frames: Frames) -> SceneHandles:
    """Add the static scene (grid, meshes, trails at frame 0) to a viser scene API."""
    scene.set_up_direction("+z")
    scene.add_grid(
        "/grid", width=float(layout.grid_size), height=float(layout.grid_size), plane="xy",
        cell_size=1.0, section_size=5.0, cell_color=(200, 204, 210), section_color=(140, 146, 156),
        position=(float(layout.grid_centre[0]), float(layout.grid_centre[1]), 0.0),
    )
    drone, star, diamond = quadcopter_mesh(), star_mesh(), diamond_mesh()
    groups = tuple(scene.add_frame(f"/groups/{g}", show_axes=False)
                   for g in safe_names(recording.group_names, prefix="g"))
    g_names = safe_names(recording.group_names, prefix="g")
    agents, trails = [], []
    for i, name in enumerate(safe_names(recording.agents, prefix="a")):
        g = int(recording.groups[i])
        agents.append(_mesh(scene, f"/groups/{g_names[g]}/agents/{name}", drone, color=group_rgb(g)))
        seg, col = trail_segments(frames, 0, i, group_rgb(g))
        trails.append(scene.add_line_segments(
            f"/groups/{g_names[g]}/trails/{name}", seg, col, thickness=_TRAIL_THICKNESS, thickness_units="screen"))
    targets = tuple(_mesh(scene, f"/targets/{name}", star, color=TARGET_RGB)
                    for name in safe_names(recording.targets, prefix="t"))
    centres = tuple(_mesh(scene, f"/groups/{g_names[g]}/centre", diamond, color=group_rgb(g), opacity=0.6)
                    for g in range(len(recording.group_names)))
    return SceneHandles(agents=tuple(agents), targets=targets, centres=centres, trails=tuple(trails), groups=groups,
                        attitude=recording.has_attitude)


def pose_frame(handles: SceneHandles, recording: Recording, frames: Frames, k: int) -> None:
    """Move every animated node to frame k."""
    for i, handle in enumerate(handles.agents):
        handle.position = frames.y[k, i]
        if handles.attitude:
            handle.wxyz = frames.q[k, i]  # viser takes (w, x, y, z) like the results
        seg, col = trail_segments(frames, k, i, group_rgb(int(recording.groups[i])))
        handles.trails[i].points = seg
        if not np.array_equal(handles.trails[i].colors, col):  # constant once the trail is full
            handles.trails[i].colors = col
    for j, handle in enumerate(handles.targets):
        handle.position = frames.r[k, j]
    for g, handle in enumerate(handles.centres):
        handle.position = frames.centres[k, g]


def _legend(recording: Recording, note: str) -> str:
    rows = "".join(
        f'<div><span style="display:inline-block;width:10px;height:10px;border-radius:2px;margin-right:6px;'
        f'background:{group_hex(g)}"></span>{html.escape(name)}</div>'
        for g, name in enumerate(recording.group_names)
    )
    return (
        '<div id="niswarm-legend" style="position:fixed;left:12px;top:10px;z-index:3;pointer-events:none;'
        "font:13px/1.45 system-ui,sans-serif;color:#1d232b;background:rgba(255,255,255,0.82);padding:8px 12px;"
        'border-radius:6px;box-shadow:0 1px 4px rgba(0,0,0,0.15)">'
        f'<div style="font-weight:600;font-size:14px">{html.escape(recording.title)}</div>{rows}'
        '<div style="font-size:11px;color:#555">★ target · ◆ formation centre · grid 1 m · ENU, +z up</div>'
        + (f'<div style="font-size:11px;color:#555" id="niswarm-sampling">{html.escape(note)}</div>' if note else "")
        + "</div>"
    )


def _finish_page(page: str, recording: Recording, note: str) -> str:
    title = html.escape(recording.title)
    if "<title>" in page:
        start, end = page.index("<title>"), page.index("</title>")
        page = page[: start + len("<title>")] + f"{title} · niswarm replay" + page[end:]
    cut = page.rindex("</body>")
    return page[:cut] + _legend(recording, note) + page[cut:]


class _Pose:
    """A pose vector as viser's setter keeps it: the last value sent, and the same
    "unchanged" rule (``np.allclose(new, current)``, rtol 1e-5, atol 1e-8, written out
    for a handful of Python floats)."""

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = tuple(map(float, value))

    def changed(self, new: tuple[float, ...]) -> bool:
        if all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(new, self.value)):
            return False
        self.value = new
        return True


def _direct_recorder(server: Any, serializer: Any) -> tuple[Any, Any, str] | None:
    """viser's message module, the serializer's insert and the scene's owner id, or None
    when this viser does not have them (then the replay takes the setters' path)."""
    try:
        from viser import _messages as messages
    except ImportError:
        return None
    insert = getattr(serializer, "_insert_message", None)
    owner = getattr(server.scene, "_owner_id", None)
    needed = ("SetPositionMessage", "SetOrientationMessage", "SceneNodeUpdateMessage")
    if insert is None or not isinstance(owner, str) or not all(hasattr(messages, n) for n in needed):
        return None
    return messages, insert, owner


def _trail_colour_frames(frames: Frames, i: int, rgb: tuple[int, int, int]) -> list[NDArray[np.uint8]]:
    """Agent i's trail colours for frames 0 .. n_trail (constant from then on)."""
    n_trail = max(1, int(round(TRAIL_SECONDS * frames.fps)))
    last = min(n_trail, frames.t.shape[0] - 1)
    return [trail_segments(frames, k, i, rgb)[1] for k in range(last + 1)]


def _record_frames_direct(recorder: tuple[Any, Any, str], serializer: Any, handles: SceneHandles,
                          recording: Recording, frames: Frames) -> None:
    """Every frame's messages straight into the serializer: the messages, values and
    order :func:`pose_frame` makes through the handles' setters, without the setters'
    per-call casts, checks and live-client buffer (≈ 10x fewer Python calls).

    Each trail's segments are slices of one float32 array of the agent's whole path (the
    values ``trail_segments`` computes); its colours stop changing once the trail is full.
    """
    messages, insert, owner = recorder

    def send(message: Any) -> None:
        message.owner = owner
        insert(message)

    agents = [(h.name, _Pose(h.position), _Pose(h.wxyz)) for h in handles.agents]
    trails = []
    for i, h in enumerate(handles.trails):
        y = frames.y[:, i]
        path = np.stack([y[:-1], y[1:]], axis=1).astype(np.float32)  # (K-1, 2, 3)
        colours = _trail_colour_frames(frames, i, group_rgb(int(recording.groups[i])))
        trails.append((h.name, path, colours, [np.array(h.points)], [np.array(h.colors)]))
    targets = [(h.name, _Pose(h.position)) for h in handles.targets]
    centres = [(h.name, _Pose(h.position)) for h in handles.centres]
    n_trail = max(1, int(round(TRAIL_SECONDS * frames.fps)))
    n = frames.t.shape[0]
    y, q, r, c = frames.y.tolist(), frames.q.tolist(), frames.r.tolist(), frames.centres.tolist()
    for k in range(n):
        for i, (name, pos, wxyz) in enumerate(agents):
            if pos.changed(tuple(y[k][i])):
                send(messages.SetPositionMessage(name, pos.value))
            if handles.attitude and wxyz.changed(tuple(q[k][i])):
                send(messages.SetOrientationMessage(name, wxyz.value))
            t_name, path, colours, points_now, colours_now = trails[i]
            seg = path[max(0, k - n_trail):k] if k > 0 else np.repeat(
                frames.y[0:1, i], 2, axis=0).astype(np.float32)[None]
            if not np.array_equal(points_now[0], seg):
                points_now[0] = seg
                send(messages.SceneNodeUpdateMessage(t_name, {"points": seg.copy()}))
            col = colours[min(k, len(colours) - 1)]
            if not np.array_equal(colours_now[0], col):
                colours_now[0] = col
                send(messages.SceneNodeUpdateMessage(t_name, {"colors": col.copy()}))
        for j, (name, pos) in enumerate(targets):
            if pos.changed(tuple(r[k][j])):
                send(messages.SetPositionMessage(name, pos.value))
        for g, (name, pos) in enumerate(centres):
            if pos.changed(tuple(c[k][g])):
                send(messages.SetPositionMessage(name, pos.value))
        dt = frames.t[k + 1] - frames.t[k] if k + 1 < n else 1.0 / frames.fps
        serializer.insert_sleep(float(dt))


def _record_frames_setters(server: Any, serializer: Any, handles: SceneHandles, recording: Recording,
                           frames: Frames) -> None:
    """Every frame through the handles' setters (:func:`pose_frame`, as the live viewer
    does): the reference the direct path must equal byte for byte."""
    for k in range(frames.t.shape[0]):
        with server.atomic():  # one event-loop wake-up per frame, not per message
            pose_frame(handles, recording, frames, k)
        dt = frames.t[k + 1] - frames.t[k] if k + 1 < frames.t.shape[0] else 1.0 / frames.fps
        serializer.insert_sleep(float(dt))


def viser_html(recording: Recording, *, fps: float = 30.0, _setters: bool = False) -> str:
    """The replay page as a string (see module docstring).

    A run longer than :data:`~niswarm.viz.FRAME_BUDGET` frames at ``fps`` is sampled at
    a lower rate, which the page states.  The frames are recorded straight into viser's
    serializer (the same bytes as through the scene handles' setters, which
    ``_setters=True`` forces; tests compare the two).
    """
    import viser

    frames = resample(recording, fps=fps)
    layout = layout_for(recording)
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a URL banner: no one will visit it
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        server.initial_camera.position = tuple(layout.camera)
        server.initial_camera.look_at = tuple(layout.look_at)
        server.initial_camera.fov = CAMERA_FOV
        server.initial_camera.far = max(1000.0, 30.0 * layout.radius)
        serializer = server.get_scene_serializer()
        with server.atomic():
            handles = populate_scene(server.scene, recording, layout, frames)
        recorder = None if _setters else _direct_recorder(server, serializer)
        if recorder is None:
            _record_frames_setters(server, serializer, handles, recording, frames)
        else:
            _record_frames_direct(recorder, serializer, handles, recording, frames)
        page = serializer.as_html()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    return _finish_page(page, recording, budget_note(float(recording.t[0]), float(recording.t[-1]), fps=fps))


def write_viser_replay(recording: Recording, out: Path, *, fps: float = 30.0) -> Path:
    """Write the self-contained viser replay of ``recording`` to ``out`` (atomically); return ``out``.

    fps: playback frames per second sampled from the results, in (0, 50].
    """
    out = Path(out)
    write_text_atomic(out, viser_html(recording, fps=fps))
    return out


