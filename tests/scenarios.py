"""Scenario files for tests: shortened copies of the shipped ones."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def short_step_in_place(folder: Path, seconds: float) -> Path:
    """step-in-place (15 s of stepping) cut to ``seconds``, written into ``folder``."""
    text = (ROOT / "services/pilot/scenarios/step-in-place.toml").read_text()
    assert "15.0" in text  # the shipped duration this replaces
    path = folder / "short.toml"
    path.write_text(text.replace("15.0", f"{seconds:.1f}"))
    return path
