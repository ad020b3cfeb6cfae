"""Owns: what the panel shows about a scene's shot besides its settings: the last message (an
outcome or an error), whether a detail run is going, and the shot's report, read from disk when
it changes. It lives in memory, not in the .blend, so that telling the user about bad input
changes nothing in the scene.
"""

import bpy

from . import shot

_shown = {}  # scene name -> Shown
_reports = {}  # report path -> (mtime, report dict)


class Shown:
    __slots__ = ("message", "is_error", "running")

    def __init__(self):
        self.message = ""
        self.is_error = False
        self.running = False


def of(scene):
    """What the panel shows for `scene`."""
    return _shown.setdefault(scene.name_full, Shown())


def say(scene, message, is_error=False):
    shown = of(scene)
    shown.message = message
    shown.is_error = is_error
    redraw()


def set_running(scene, running):
    of(scene).running = running
    redraw()


def forget_all():
    """A new file was loaded: nothing shown belongs to it."""
    _shown.clear()
    _reports.clear()


def report(paths):
    """The shot's report (`detailed/SHOT.report.json`), re-read only when the file changes."""
    stamp = shot.mtime(paths.report)
    if stamp is None:
        return None
    cached = _reports.get(paths.report)
    if cached is None or cached[0] != stamp:
        cached = (stamp, shot.read_report(paths.report))
        _reports[paths.report] = cached
    return cached[1]


def redraw():
    """Asks every 3D view and Dope Sheet to redraw (there are none in background mode)."""
    wm = bpy.context.window_manager
    for window in wm.windows if wm else ():
        for area in window.screen.areas:
            if area.type in {"VIEW_3D", "DOPESHEET_EDITOR"}:
                area.tag_redraw()
