"""Missing chromium skips the browser tests, or fails them loudly when CI requires a browser."""

from __future__ import annotations

from pathlib import Path

import pytest
import viz_browser


def test_missing_chromium_skips(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(viz_browser, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.delenv("NISWARM_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="not installed"):
        viz_browser.require_browser()


def test_missing_chromium_fails_when_required(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(viz_browser, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.setenv("NISWARM_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="NISWARM_REQUIRE_BROWSER=1 but .* not installed"):
        viz_browser.require_browser()
