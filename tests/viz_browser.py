"""Headless Debian chromium through Playwright for the replay tests (marker ``browser``).

Never ``playwright install``: the browser is /usr/bin/chromium. Missing chromium (or
playwright) skips, unless NISWARM_REQUIRE_BROWSER=1 (CI), which fails loudly.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 720}
# Chromium's own harmless GL driver chatter under SwiftShader (console "warning"s only).
_BENIGN = ("GPU stall due to ReadPixels", "GL Driver Message")


def require_browser() -> None:
    """Skip (or, with NISWARM_REQUIRE_BROWSER=1, fail) when chromium/playwright is absent."""
    problem = None
    if not CHROMIUM.exists():
        problem = f"{CHROMIUM} not installed (apt-get install chromium)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            problem = "playwright for Python not installed"
    if problem is not None:
        if os.environ.get("NISWARM_REQUIRE_BROWSER") == "1":
            pytest.fail(f"NISWARM_REQUIRE_BROWSER=1 but {problem}", pytrace=False)
        pytest.skip(problem)


@dataclass
class LoadedPage:
    """A page opened from file:// with every request, page error and console error recorded."""

    page: Any
    url: str
    requests: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)

    def foreign_requests(self) -> list[str]:
        """Requests other than the file itself and data:/blob: URLs."""
        return [u for u in self.requests if u != self.url and not u.startswith(("data:", "blob:"))]

    def next_frames(self, count: int = 3) -> None:
        """Wait for ``count`` animation frames (a render after a seek)."""
        self.page.evaluate(
            "(n) => new Promise(r => { const f = (k) => k ? requestAnimationFrame(() => f(k - 1)) : r(); f(n); "
            "})", count
        )

    def screenshot(self, out: Path) -> np.ndarray:
        """(H, W, 3) uint8 RGB screenshot, also saved to ``out``."""
        from PIL import Image

        data = self.page.screenshot(path=str(out))
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


@pytest.fixture(scope="module")
def chromium_context() -> Iterator[Any]:
    """One headless chromium (fresh user-data dir) per test module."""
    require_browser()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="niswarm-chromium-") as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=FLAGS, viewport=VIEWPORT
        )
        try:
            yield context
        finally:
            context.close()


def open_file(context: Any, html: Path, *, ready: str, timeout_ms: float = 60_000) -> LoadedPage:
    """Open ``html`` from file:// and wait until the JS expression ``ready`` is truthy."""
    url = html.resolve().as_uri()
    page = context.new_page()
    loaded = LoadedPage(page=page, url=url)
    page.on("request", lambda r: loaded.requests.append(r.url))
    page.on("pageerror", lambda e: loaded.page_errors.append(str(e)))
    page.on(
        "console",
        lambda m: (loaded.console_errors.append(m.text)
                   if m.type == "error" and not m.text.startswith(_BENIGN) else None),
    )
    page.goto(url)
    page.wait_for_function(ready, timeout=timeout_ms)
    return loaded


def region(img: np.ndarray, x: float, y: float, half: int = 22) -> np.ndarray:
    """The (2·half)² pixel square centred on (x, y), clipped to the image, as float."""
    h, w = img.shape[:2]
    x0, x1 = max(0, int(x) - half), min(w, int(x) + half)
    y0, y1 = max(0, int(y) - half), min(h, int(y) + half)
    return img[y0:y1, x0:x1].astype(np.float64)


# Captures three.js scenes, renderers and the last perspective camera rendered, through
# three.js's devtools hook (viser's client exposes no globals).
THREE_HOOK = """
window.__niswarmThree = { scenes: [], renderers: [], camera: null };
window.__THREE_DEVTOOLS__ = new EventTarget();
window.__THREE_DEVTOOLS__.addEventListener("observe", (e) => {
  const o = e.detail;
  if (o && o.isScene) window.__niswarmThree.scenes.push(o);
  else if (o && o.isWebGLRenderer) {
    window.__niswarmThree.renderers.push(o);
    const render = o.render.bind(o);
    o.render = (scene, camera) => {
      if (camera && camera.isPerspectiveCamera) window.__niswarmThree.camera = camera;
      return render(scene, camera);
    };
  }
});
"""
