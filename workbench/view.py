"""`workbench view PRESET`: the run loop shown live in a GGUI window (see workbench.viewer)."""
from __future__ import annotations

from pathlib import Path

from .errors import WorkbenchError


def view(preset_path: str, overrides: list[str], arch: str = "cpu") -> None:
    from . import preset
    from .cli import start_taichi
    from .render import RenderUnavailable
    from .run import Run
    from .viewer import DisplayUnavailable, require_display, run_viewer
    p = preset.load(preset_path, overrides)
    try:
        require_display()          # before Taichi or GLFW: without a display GLFW kills the process
    except DisplayUnavailable as exc:
        raise WorkbenchError(str(exc)) from None
    start_taichi(arch, p.precision, p.threads)
    run = Run(p, Path("outputs") / p.name / "view", arch=arch)
    run.out.mkdir(parents=True, exist_ok=True)
    run.start()
    run.begin()
    try:
        saved = run_viewer(run, size=tuple(p.render.size), title=f"packing workbench: {p.name}")
    except (DisplayUnavailable, RenderUnavailable) as exc:
        raise WorkbenchError(str(exc)) from None
    for path in saved:
        print(path)
