"""Self-contained meshcat replay: one HTML file, no server, no network.

meshcat's own ``Visualizer`` drives an offline window that records every command
into meshcat's scene tree (no zmq socket, no tornado server); ``static_html()``
then renders that tree with meshcat's bundled three.js viewer. The page decodes
its commands synchronously in order (no ``fetch``), so the animation binds to
objects that already exist.

Scene (ENU, +Z up; meshcat's root frame is Z-up, its camera lives in three.js's
y-up frame, handled in the page script): quadcopter meshes posed per frame
(quaternion tracks use three.js's x, y, z, w order), group colours, fading trails
(line strips in bands of falling opacity, sharing one position buffer, whose
draw ranges the page script follows from the animation clock), gold
stars for targets, diamonds for group formation centres, a 1 m ground grid, a time
readout and legend, looping playback, a camera framing every agent.
"""

from __future__ import annotations

import html
import json
import math
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import umsgpack

with warnings.catch_warnings():  # meshcat.visualizer imports zmq.eventloop.ioloop (deprecated)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    from meshcat.animation import Animation, AnimationClip, AnimationTrack
    from meshcat.servers.tree import SceneTree, find_node

from niswarm.orchestrator.results import write_text_atomic

from ._mesh import TriMesh, diamond_mesh, quadcopter_mesh, star_mesh
from ._recording import Frames, Recording, budget_note, resample
from ._scene import (
    CAMERA_FOV,
    FRAME_MARGIN,
    TRAIL_BANDS,
    VIEW_FORWARD,
    Layout,
    frames_per_band,
    framing_extent,
    grid_lines,
    layout_for,
    safe_names,
)
from ._style import TARGET_RGB, group_hex, group_rgb

__all__ = ["write_meshcat_replay", "meshcat_html", "MESHCAT_ROOT"]

MESHCAT_ROOT = ("meshcat", "niswarm")  # scene path of everything this module draws


class _OfflineWindow:
    """Stands in for meshcat's ViewerWindow: keeps meshcat's scene tree, never opens a socket.

    ``send`` applies a command the way meshcat's server does (set_object resets the
    node's properties, set_property appends, set_transform/set_animation replace).
    The animation is kept apart so the page applies it after every object exists.
    """

    def __init__(self) -> None:
        self.tree = SceneTree()
        self.animation: bytes | None = None

    def send(self, command: Any) -> None:
        data = command.lower()
        packed = umsgpack.packb(data, force_float_precision="single")  # three.js stores float32 anyway
        kind = data["type"]
        if kind == "set_animation":
            self.animation = packed
            return
        node = find_node(self.tree, [p for p in data["path"].split("/") if p])
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_transform":
            node.transform = packed
        else:
            raise ValueError(f"offline meshcat window cannot record a {kind!r} command")

    def get_scene(self) -> str:
        """meshcat's static page for the recorded tree (its server's get_scene, run in-process)."""
        from meshcat.servers.zmqserver import ZMQWebSocketBridge  # imported (warning-free) above

        if self.animation is not None:
            self.tree["~animation"].animation = self.animation  # walked last
        reply: list[bytes] = []

        class _Socket:
            @staticmethod
            def send(data: bytes) -> None:
                reply.append(data)

        class _Bridge:
            tree = self.tree
            zmq_socket = _Socket()

        ZMQWebSocketBridge.handle_zmq(_Bridge(), [b"get_scene"])  # type: ignore[arg-type]
        return reply[0].decode("utf-8")


def _rgb_int(rgb: tuple[int, int, int]) -> int:
    return (rgb[0] << 16) | (rgb[1] << 8) | rgb[2]


def _mesh_object(mesh: TriMesh, *, color: tuple[int, int, int], opacity: float = 1.0) -> mg.Mesh:
    geometry = mg.TriangularMeshGeometry(mesh.vertices, mesh.faces)
    return mg.Mesh(geometry, mg.MeshPhongMaterial(color=_rgb_int(color), opacity=opacity, reflectivity=0.3))


def _track(name: str, jstype: str, frames: list[float], values: list[Any]) -> AnimationTrack:
    return AnimationTrack(name, jstype, frames=frames, values=values)


def _pose_clip(frame_keys: list[float], pos: np.ndarray, quat_wxyz: np.ndarray | None, fps: float) -> AnimationClip:
    tracks = {"position": _track("position", "vector3", frame_keys, pos.tolist())}
    if quat_wxyz is not None:
        xyzw = quat_wxyz[:, [1, 2, 3, 0]]  # three.js quaternion tracks are (x, y, z, w)
        tracks["quaternion"] = _track("quaternion", "quaternion", frame_keys, xyzw.tolist())
    return AnimationClip(tracks=tracks, fps=fps)


def _build_scene(vis: meshcat.Visualizer, recording: Recording, frames: Frames, layout: Layout) -> Animation:
    root = vis["niswarm"]
    vis["/Grid"].set_property("visible", False)  # meshcat's default 0.5 m grid at the origin
    vis["/Background"].set_property("top_color", [0.97, 0.975, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.84, 0.90])
    grid = grid_lines(layout).astype(np.float32).T
    root["grid"].set_object(mg.LineSegments(mg.PointsGeometry(grid), mg.LineBasicMaterial(color=0x9aa0a8)))
    frame_keys = [float(v) for v in (frames.t - frames.t[0]) * frames.fps]
    anim = Animation(default_framerate=frames.fps)
    drone = quadcopter_mesh()
    for i, name in enumerate(safe_names(recording.agents, prefix="a")):
        rgb = group_rgb(int(recording.groups[i]))
        node = root["agents"][name]
        node.set_object(_mesh_object(drone, color=rgb))
        anim.clips[node.path] = _pose_clip(frame_keys, frames.y[:, i],
                                           frames.q[:, i] if recording.has_attitude else None, frames.fps)
        trail = frames.y[:, i].astype(np.float32).T  # the page clones bands 1.. sharing this buffer
        material = mg.LineBasicMaterial(color=_rgb_int(rgb), opacity=_TRAIL_OPACITY, transparent=True, linewidth=2)
        root["trails"][name]["b0"].set_object(mg.Line(mg.PointsGeometry(trail), material))
    star = star_mesh()
    for k, name in enumerate(safe_names(recording.targets, prefix="t")):
        node = root["targets"][name]
        node.set_object(_mesh_object(star, color=TARGET_RGB))
        anim.clips[node.path] = _pose_clip(frame_keys, frames.r[:, k], None, frames.fps)
    diamond = diamond_mesh()
    for g, name in enumerate(safe_names(recording.group_names, prefix="g")):
        node = root["centres"][name]
        node.set_object(_mesh_object(diamond, color=group_rgb(g), opacity=0.55))
        anim.clips[node.path] = _pose_clip(frame_keys, frames.centres[:, g], None, frames.fps)
    return anim


_TRAIL_OPACITY = 0.85  # newest band; band b of B has opacity 0.85 (1 - b/B)

_FETCH = re.compile(
    r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)\s*'
    r"\.then\(res => res\.arrayBuffer\(\)\)\s*"
    r"\.then\(buffer => viewer\.handle_command_bytearray\(new Uint8Array\(buffer\)\)\);"
)

_DECODE_JS = """<script>
function __niswarmCommand(b64) {
  const bin = atob(b64); const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  viewer.handle_command_bytearray(bytes);
}
</script>
"""

_HUD_CSS = """<style>
#niswarm-hud { position: absolute; left: 12px; top: 10px; z-index: 5; pointer-events: none;
  font: 13px/1.45 system-ui, sans-serif; color: #1d232b; background: rgba(255,255,255,0.82);
  padding: 8px 12px; border-radius: 6px; box-shadow: 0 1px 4px rgba(0,0,0,0.15); }
#niswarm-hud .title { font-weight: 600; font-size: 14px; }
#niswarm-hud .time { font-family: ui-monospace, monospace; font-size: 15px; }
#niswarm-hud .sw { display: inline-block; width: 10px; height: 10px; border-radius: 2px; margin-right: 6px; }
</style>
"""

_PAGE_JS = """<script>
(function () {
  const cfg = %(cfg)s;
  const enuToThree = (p) => [p[0], p[2], -p[1]];  // meshcat's camera frame is three.js y-up
  viewer.camera.fov = cfg.fov;
  viewer.camera.far = cfg.far;
  // Frame every agent and target for the window's own aspect ratio (a tall window needs
  // the camera further back than the 16:9 framing of cfg.camera), again on every resize.
  const frame = () => {
    const el = viewer.renderer.domElement;
    const aspect = Math.max(el.clientWidth, 1) / Math.max(el.clientHeight, 1);
    const tanV = cfg.margin * Math.tan(cfg.fov * Math.PI / 360), tanH = tanV * aspect;
    let dist = 1.5;
    for (const [a, b, c] of cfg.extent) dist = Math.max(dist, Math.max(a / tanH, b / tanV) - c);
    const eye = cfg.lookAt.map((v, d) => v - dist * cfg.forward[d]);
    viewer.camera.position.set(...enuToThree(eye));
    viewer.controls.target.set(...enuToThree(cfg.lookAt));
    viewer.controls.update();
    viewer.set_3d_pane_size();
    viewer.set_dirty();
  };
  viewer.set_3d_pane_size();
  frame();
  window.addEventListener("resize", frame);
  const readout = document.getElementById("niswarm-time");
  // Fading trails: band b shows frames [k - (b+1)P, k - bP] of the agent's path (line strip).
  // Band 0 came from Python; bands 1.. share its position buffer with fainter materials.
  const THREE = MeshCat.THREE;
  const bands = [];
  const trails = {};
  for (const agent of cfg.agents) {
    const base = viewer.scene_tree.find(cfg.root.concat(["trails", agent, "b0", "<object>"])).object;
    trails[agent] = [base];
    bands.push({ b: 0, obj: base });
    for (let b = 1; b < cfg.bands; b++) {
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute("position", base.geometry.getAttribute("position"));
      const material = base.material.clone();
      material.opacity = cfg.trailOpacity * (1 - b / cfg.bands);
      material.transparent = true;
      const line = new THREE.Line(geometry, material);
      line.name = "b" + b;
      base.parent.add(line);
      trails[agent].push(line);
      bands.push({ b: b, obj: line });
    }
  }
  let lastFrame = -1;
  const tick = () => {
    const actions = viewer.animator.actions;
    const t = actions.length ? actions[0].time : 0;
    readout.textContent = "t = " + (cfg.t0 + t).toFixed(2) + " s / " + cfg.t1.toFixed(2) + " s";
    const k = Math.min(cfg.lastFrame, Math.floor(t * cfg.fps + 1e-6));
    if (k !== lastFrame) {
      for (const band of bands) {
        const stop = Math.max(0, k - band.b * cfg.perBand);
        const start = Math.max(0, k - (band.b + 1) * cfg.perBand);
        if (band.obj.geometry) band.obj.geometry.setDrawRange(start, stop - start + 1);
      }
      lastFrame = k;
      viewer.set_dirty();
    }
    requestAnimationFrame(tick);
  };
  tick();
  window.niswarm = { t0: cfg.t0, root: cfg.root, trails: trails,
    seek: (t) => { viewer.animator.pause(); viewer.animator.seek(t - cfg.t0); },
    play: () => viewer.animator.play() };
})();
</script>
"""


def _json_for_script(obj: Any) -> str:
    return json.dumps(obj).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _hud(recording: Recording, note: str) -> str:
    rows = "".join(
        f'<div><span class="sw" style="background:{group_hex(g)}"></span>{html.escape(name)}</div>'
        for g, name in enumerate(recording.group_names)
    )
    return (
        f'<div id="niswarm-hud"><div class="title">{html.escape(recording.title)}</div>'
        f'<div class="time" id="niswarm-time">t = {recording.t[0]:.2f} s</div>{rows}'
        + (f'<div style="font-size:11px;color:#555" id="niswarm-sampling">{html.escape(note)}</div>' if note else "")
        + '<div style="font-size:11px;color:#555">★ target · ◆ formation centre · grid 1 m · ENU, +z up</div></div>\n'
    )


_EXACT_EXTENT = 5000  # framed points sent as they are up to this many (exp1, 40 s: ~2000)


def _coarse_extent(recording: Recording) -> list[list[float]]:
    """framing_extent for the page: as it is for up to _EXACT_EXTENT points (the 16:9 view
    is then layout_for's camera), else on a 5 cm grid rounded outwards (a and b up, c
    down: never a closer camera than the exact points need), each cell once."""
    cell = 0.05
    exact = framing_extent(recording)
    if len(exact) <= _EXACT_EXTENT:
        return exact.tolist()
    ext = exact / cell
    coarse = np.unique(np.stack([np.ceil(ext[:, 0]), np.ceil(ext[:, 1]), np.floor(ext[:, 2])], axis=1), axis=0)
    return (coarse * cell).round(6).tolist()


def _finish_page(page: str, recording: Recording, frames: Frames, layout: Layout, note: str) -> str:
    commands = len(_FETCH.findall(page))
    if commands == 0:
        raise RuntimeError("meshcat's static page changed shape: no embedded commands found")
    page = _FETCH.sub(lambda m: f'__niswarmCommand("{m.group(1)}");', page)
    if "<body>" not in page:
        raise RuntimeError("meshcat's static page changed shape: no <body>")
    page = page.replace("<body>", "<body>\n" + _DECODE_JS, 1)  # defined before the commands run
    page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(recording.title)} · niswarm replay</title>", 1)
    cfg = {
        "fov": math.degrees(CAMERA_FOV), "far": max(100.0, 30.0 * layout.radius),
        "camera": layout.camera.tolist(), "lookAt": layout.look_at.tolist(),
        "forward": VIEW_FORWARD.tolist(), "margin": FRAME_MARGIN,
        "extent": _coarse_extent(recording),
        "t0": float(recording.t[0]), "t1": float(recording.t[-1]), "root": list(MESHCAT_ROOT),
        "agents": list(safe_names(recording.agents, prefix="a")), "bands": TRAIL_BANDS, "trailOpacity": _TRAIL_OPACITY,
        "perBand": frames_per_band(frames.fps),
        "fps": frames.fps, "lastFrame": int(frames.t.shape[0] - 1),
    }
    tail = _HUD_CSS + _hud(recording, note) + _PAGE_JS % {"cfg": _json_for_script(cfg)}
    cut = page.rindex("</body>")
    return page[:cut] + tail + page[cut:]


def meshcat_html(recording: Recording, *, fps: float = 30.0) -> str:
    """The replay page as a string (see module docstring); a run longer than
    :data:`~niswarm.viz.FRAME_BUDGET` frames at ``fps`` is sampled at a lower rate, which
    the page states."""
    frames = resample(recording, fps=fps)
    layout = layout_for(recording)
    window = _OfflineWindow()
    vis = meshcat.Visualizer(window=window)
    anim = _build_scene(vis, recording, frames, layout)
    vis.set_animation(anim, play=True, repetitions=math.inf)
    note = budget_note(float(recording.t[0]), float(recording.t[-1]), fps=fps)
    return _finish_page(vis.static_html(), recording, frames, layout, note)


def write_meshcat_replay(recording: Recording, out: Path, *, fps: float = 30.0) -> Path:
    """Write the self-contained meshcat replay of ``recording`` to ``out`` (atomically); return ``out``.

    fps: playback frames per second sampled from the results, in (0, 50].
    """
    out = Path(out)
    write_text_atomic(out, meshcat_html(recording, fps=fps))
    return out
